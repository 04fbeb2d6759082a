"""Neural corrections of an acausal model: zero at the start, a known correction against the
closed form, and (slow) the gradient with respect to the weights against finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.acausal import AcausalModelError, NeuralDAEBlock, add_neural_correction

from .helpers import run
from .test_parameters import _rc_block


def test_zero_initialised_correction_leaves_the_model_unchanged():
    block, c = _rc_block(R=1.0, C=0.5)
    hybrid = add_neural_correction(block, hidden=(8,), key=3)
    assert set(hybrid.dynamic_parameters) == {"r1_R", "c1_C", "vs_v", "nn_W0", "nn_b0", "nn_W1", "nn_b1"}
    assert hybrid.parameter_names_for(c) == ["c1_C"]
    t, y = run(hybrid, 2.0, ["vm_v"])
    assert np.max(np.abs(y["vm_v"] - (1 - np.exp(-t / 0.5)))) < 1e-8


def test_linear_correction_against_the_closed_form():
    block, _ = _rc_block(R=1.0, C=0.5)
    a, b = -0.7, 0.3  # V' = (1 - V)/(R C) + a V + b
    hybrid = NeuralDAEBlock(block, lambda x, th: th["w"] @ x + th["b"], {"w": np.array([[a]]), "b": np.array([b])},
                            rows=["c1_V"], name="hyb")
    t, y = run(hybrid, 2.0, ["vm_v"])
    k = 1 / 0.5 - a
    assert np.max(np.abs(y["vm_v"] - (2.0 + b) / k * (1 - np.exp(-k * t)))) < 1e-8
    with pytest.raises(AcausalModelError, match=r"'vm_v' is not a differential state of 'rc'; choose from \['c1_V'\]"):
        NeuralDAEBlock(block, lambda x, th: x, {}, rows=["vm_v"])
    with pytest.raises(AcausalModelError, match=r"clash with component parameters"):
        NeuralDAEBlock(block, lambda x, th: x, {"r1_R": 1.0}, rows=["c1_V"])


@pytest.mark.slow  # reverse mode through the solver
def test_gradient_wrt_network_weights_matches_finite_differences():
    block, _ = _rc_block(R=1.0, C=0.5)
    hybrid = add_neural_correction(block, hidden=(4,), key=1)
    opts = jx.SimulatorOptions(enable_autodiff=True, rtol=1e-10, atol=1e-12)
    w1 = jnp.asarray(hybrid.dynamic_parameters["nn_W1"])

    def final_voltage(w):
        ctx = hybrid.create_context()
        ctx.parameters["nn_W1"] = w
        return jx.simulate(hybrid, ctx, (0.0, 1.0), options=opts).context.continuous_state[0]

    w0 = w1 + 0.1
    grad = np.asarray(jax.grad(final_voltage)(w0))
    eps = 1e-5
    for j in range(w0.shape[1]):
        e = jnp.zeros_like(w0).at[0, j].set(eps)
        fd = (float(final_voltage(w0 + e)) - float(final_voltage(w0 - e))) / (2 * eps)
        assert grad[0, j] == pytest.approx(fd, rel=1e-5, abs=1e-9)
