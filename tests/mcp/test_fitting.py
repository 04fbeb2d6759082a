"""fit_parameters: exact gradients (forward and reverse mode) against central differences; CSV data; errors."""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np
import pytest

from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec
from mcp_server.errors import ToolError
from mcp_server.fitting import _loss_function, fit_parameters, parse_data
from mcp_server.limits import Limits
from mcp_server.runner import prepare, simulator_options
from mcp_server.sessions import Session

SPEC = ModelSpec(name="fo", blocks=[
    BlockSpec(type="Step", name="u", parameters={"step_time": 0.5}),
    BlockSpec(type="ExpressionODE", name="plant", parameters={
        "states": ["y"], "equations": ["(K*u - y)/tau"], "inputs": ["u"], "parameters": {"K": 1.0, "tau": 1.0}}),
], connections=[ConnectionSpec(source="u.0", target="plant.u")])


def _truth(t, K=2.5, tau=1.8):
    return np.where(t > 0.5, K * (1 - np.exp(-(t - 0.5) / tau)), 0.0)


def test_gradients_are_exact_in_both_modes():
    session = Session("t", Limits(), time.monotonic)
    t = np.linspace(0.0, 6.0, 61)
    prepared = prepare(session, SPEC, ["plant.out_0"])
    names = {"plant.out_0[0]": ("plant.out_0", (0,))}
    shapes = {"plant.K": (), "plant.tau": ()}
    args = (jnp.ones(2), prepared.context, jnp.asarray(6.0), jnp.asarray(t), {"plant.out_0[0]": jnp.asarray(_truth(t))})
    grads = {}
    for mode, extra in (("forward", {"diff_mode": "forward"}), ("reverse", {"enable_autodiff": True})):
        options = simulator_options(SPEC, session.limits, stop_time=6.0, max_steps=20_000, buffer_length=2048,
                                    **extra)
        fn = _loss_function(prepared.diagram, prepared.signals, ["plant.K", "plant.tau"], shapes, names, mode,
                            options)
        z = jnp.array([1.3, 0.9])
        (value, _, r), derivative = fn(z, *args)
        grad = np.asarray(derivative) if mode == "reverse" else 2 * np.asarray(derivative).T @ np.asarray(r)
        assert float(value) == pytest.approx(float(np.sum(np.asarray(r) ** 2)))
        h = 1e-5
        fd = [(float(fn(z + h * e, *args)[0][0]) - float(fn(z - h * e, *args)[0][0])) / (2 * h)
              for e in jnp.eye(2)]
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-9)
        grads[mode] = grad
    np.testing.assert_allclose(grads["forward"], grads["reverse"], rtol=1e-9)


@pytest.mark.parametrize("method", ["least_squares", "lbfgs"])
def test_fit_recovers_noise_free_parameters_from_csv(method):
    session = Session("t", Limits(), time.monotonic)
    t = np.linspace(0.0, 10.0, 101)
    csv = "time,plant.out_0[0]\n" + "\n".join(f"{a:.6f},{b:.9f}" for a, b in zip(t, _truth(t)))
    data = parse_data(csv, session.limits)
    out = fit_parameters(session, SPEC, ["plant.K", "plant.tau"], data, {"plant.tau": [0.01, None]}, 100, method)
    assert out.values["plant.K"] == pytest.approx(2.5, rel=1e-3)
    assert out.values["plant.tau"] == pytest.approx(1.8, rel=2e-3)
    assert out.loss_final < 1e-6 < out.loss_initial and out.converged
    assert ("least squares" if method == "least_squares" else "L-BFGS-B") in out.method


@pytest.mark.parametrize("data, message", [
    ({"plant.out_0": [1, 2]}, "data needs a 'time' list"),
    ({"time": [0, 1, 0.5], "plant.out_0": [1, 2, 3]}, "non-decreasing"),
    ({"time": [0, 1]}, "no measured signal"),
    ({"time": [0, 1], "plant.out_0": [1, float("nan")]}, "non-finite"),
    ("time,y\n0,1\n1,x\n", "not a number"),
    ("time\n", "header row and at least two data rows"),
])
def test_bad_data_is_explained(data, message):
    with pytest.raises(ToolError, match=message.replace("(", r"\(")):
        parse_data(data, Limits())


def test_fit_errors_name_the_fix():
    session = Session("t", Limits(), time.monotonic)
    data = parse_data({"time": [0.0, 1.0, 2.0], "plant.out_0[0]": [0.0, 0.5, 0.8]}, session.limits)
    with pytest.raises(ToolError, match="lower 2.0 is above upper 1.0; swap them"):
        fit_parameters(session, SPEC, ["plant.K"], data, {"plant.K": [2.0, 1.0]}, 10)
    with pytest.raises(ToolError, match=r"bounds for \['plant.tau'\], which are not among"):
        fit_parameters(session, SPEC, ["plant.K"], data, {"plant.tau": [0.0, 1.0]}, 10)
    with pytest.raises(ToolError, match="has no parameter 'Kp'"):
        fit_parameters(session, SPEC, ["plant.Kp"], data, None, 10)
