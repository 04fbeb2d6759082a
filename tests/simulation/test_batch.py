"""simulate_batch: batched initial states, errors, and per-member failures."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework import errors


class Decay(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", 1.0)
        self.declare_continuous_state(default_value=jnp.array([1.0, 2.0]), ode=lambda t, s, k: -k * s.continuous_state)
        self.declare_continuous_state_output()


def _diagram():
    builder = jx.DiagramBuilder()
    blk = builder.add(Decay(name="d"))
    return builder.build(), blk


def test_batched_initial_states_and_parameters_together():
    diagram, blk = _diagram()
    x0 = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, 3.0]])
    k = np.array([0.5, 1.0, 2.0])
    res = jx.simulate_batch(diagram, (0.0, 2.0), param_batches={"d.k": k}, initial_states={"d": x0},
                            recorded_signals={"x": blk.output_ports[0]})
    final = np.asarray(res.final_states[0].continuous_state)
    np.testing.assert_allclose(final, x0 * np.exp(-2.0 * k)[:, None], rtol=1e-6)
    assert res.outputs["x"].shape == (3, res.time.shape[0], 2)
    np.testing.assert_allclose(res.mean("x")[0], x0.mean(axis=0))


def test_batch_errors_name_the_problem():
    diagram, blk = _diagram()
    rec = {"x": blk.output_ports[0]}
    with pytest.raises(errors.ParameterError, match="leading batch sizes differ"):
        jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"d.k": np.ones(3)}, initial_states={"d": np.ones((2, 2))},
                          recorded_signals=rec)
    with pytest.raises(errors.ParameterError, match="has no parameter 'q'"):
        jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"d.q": np.ones(3)}, recorded_signals=rec)
    with pytest.raises(errors.ParameterError, match="needs recorded_signals"):
        jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"d.k": np.ones(3)})


def test_failing_members_are_reported_by_index():
    diagram, blk = _diagram()
    opts = jx.SimulatorOptions(max_steps=300)
    # Member 1 is very stiff for an explicit solver and runs out of steps.
    with pytest.raises(errors.SimulationError, match=r"1 of 3 runs did not reach t_end \(member 1: step budget"):
        jx.simulate_batch(diagram, (0.0, 10.0), param_batches={"d.k": np.array([1.0, 5000.0, 1.0])},
                          options=opts, recorded_signals={"x": blk.output_ports[0]})


def test_jacfwd_with_respect_to_the_initial_state():
    blk = Decay()
    opts = jx.SimulatorOptions(diff_mode="forward", rtol=1e-10, atol=1e-12)

    def final(x0):
        return jx.simulate(blk, blk.create_context().with_continuous_state(x0), (0.0, 1.0),
                           options=opts).context.continuous_state

    np.testing.assert_allclose(jax.jacfwd(final)(jnp.array([1.0, 1.0])), np.exp(-1.0) * np.eye(2), rtol=1e-8)
