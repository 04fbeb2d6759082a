"""jaxonomy.optimization.fit_parameters: exact derivatives against central differences, recovery of known
parameters with both methods, the compiled loss reused, and the errors."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.library import ExpressionODE, Step
from jaxonomy.optimization import FitError, fit_parameters
from jaxonomy.optimization.fitting import loss_function, signal_component, signal_values


def _plant():
    builder = jx.DiagramBuilder()
    u = builder.add(Step(step_time=0.5, name="u"))
    plant = builder.add(ExpressionODE(states=["y"], equations=["(K*u - y)/tau"], inputs=["u"],
                                      parameters={"K": 1.0, "tau": 1.0}, name="plant"))
    builder.connect(u.output_ports[0], plant.input_ports[0])
    diagram = builder.build()
    return diagram, diagram.create_context()


def _truth(t, K=2.5, tau=1.8):
    return np.where(t > 0.5, K * (1 - np.exp(-(t - 0.5) / tau)), 0.0)


def test_gradients_are_exact_in_both_modes():
    diagram, context = _plant()
    t = np.linspace(0.0, 6.0, 61)
    ports = {"plant.out_0": diagram["plant"].output_ports[0]}
    names = {"plant.out_0": ("plant.out_0", ())}
    shapes = {"plant.K": (), "plant.tau": ()}
    args = (jnp.ones(2), context, jnp.asarray(6.0), jnp.asarray(t), {"plant.out_0": jnp.asarray(_truth(t))})
    grads = {}
    for mode, extra in (("forward", {"diff_mode": "forward"}), ("reverse", {"enable_autodiff": True})):
        options = jx.SimulatorOptions(max_steps=20_000, buffer_length=2048, max_minor_step_size=0.05, **extra)
        fn = loss_function(diagram, ports, ["plant.K", "plant.tau"], shapes, names, mode, options)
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
def test_fit_recovers_noise_free_parameters(method):
    diagram, context = _plant()
    t = np.linspace(0.0, 10.0, 101)
    cache: dict = {}
    options = jx.SimulatorOptions(max_minor_step_size=0.025, buffer_length=4096)
    # 'plant.out_0[0]' and 'plant.out_0' name the same one-state output.
    out = fit_parameters(diagram, context, ["plant.K", "plant.tau"], t, {"plant.out_0[0]": _truth(t)},
                         bounds={"plant.tau": (0.01, None)}, max_iterations=100, method=method, options=options,
                         cache=cache)
    assert out.values["plant.K"] == pytest.approx(2.5, rel=1e-3)
    assert out.values["plant.tau"] == pytest.approx(1.8, rel=2e-3)
    assert out.loss_final < 1e-6 < out.loss_initial and out.converged
    assert ("least squares" if method == "least_squares" else "L-BFGS-B") in out.method
    assert len(cache) == 1  # the compiled loss is kept for the next fit of this structure


def test_fit_errors_name_the_fix():
    diagram, context = _plant()
    t, y = [0.0, 1.0, 2.0], {"plant.out_0": [0.0, 0.5, 0.8]}
    with pytest.raises(FitError, match="lower 2.0 is above upper 1.0; swap them"):
        fit_parameters(diagram, context, ["plant.K"], t, y, {"plant.K": [2.0, 1.0]}, 10)
    with pytest.raises(FitError, match=r"bounds for \['plant.tau'\], which are not among"):
        fit_parameters(diagram, context, ["plant.K"], t, y, {"plant.tau": [0.0, 1.0]}, 10)
    with pytest.raises(FitError, match="cannot fit 'plant.Kp'"):
        fit_parameters(diagram, context, ["plant.Kp"], t, y, None, 10)
    with pytest.raises(FitError, match="give at least one parameter"):
        fit_parameters(diagram, context, [], t, y)
    with pytest.raises(FitError, match="method='newton' is not known"):
        fit_parameters(diagram, context, ["plant.K"], t, y, method="newton")
    with pytest.raises(FitError, match="block 'plant' has no output port 'out_7'; its outputs are out_0"):
        fit_parameters(diagram, context, ["plant.K"], t, {"plant.out_7": [0.0, 0.5, 0.8]})


def test_signal_names():
    assert signal_component("plant.out_0[1]") == ("plant.out_0", (1,))
    assert signal_component(" plant.out_0 ") == ("plant.out_0", ())
    one = np.arange(4.0).reshape(4, 1)
    np.testing.assert_array_equal(signal_values(one, ()), np.arange(4.0))
    np.testing.assert_array_equal(signal_values(one, (0,)), np.arange(4.0))
    np.testing.assert_array_equal(signal_values(np.arange(4.0), (0,)), np.arange(4.0))
    two = np.arange(8.0).reshape(4, 2)
    np.testing.assert_array_equal(signal_values(two, (1,)), two[:, 1])
