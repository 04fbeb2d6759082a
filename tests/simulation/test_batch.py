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


class _Ball(jx.LeafSystem):
    """Falls from 5 m under `g` and bounces with restitution 0.8 (events: two rows at each bounce)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", 9.81)
        self.declare_continuous_state(default_value=jnp.array([5.0, 0.0]),
                                      ode=lambda t, s, g: jnp.array([s.continuous_state[1], -g]))
        self.declare_continuous_state_output()
        self.declare_zero_crossing(lambda t, s, g: s.continuous_state[0],
                                   lambda t, s, g: s.with_continuous_state(jnp.array([0.0, -0.8 * s.continuous_state[1]])),
                                   direction="positive_then_non_positive")


def _resampled_single_runs(block, t_span, name, values, grid):
    """Each member run alone by `simulate`, its recorded rows interpolated linearly onto `grid` by NumPy."""
    rows = []
    for v in values:
        res = jx.simulate(block, block.create_context().with_parameter(name, float(v)), t_span,
                          recorded_signals={"x": block.output_ports[0]})
        x = np.asarray(res.outputs["x"])
        rows.append(np.stack([np.interp(grid, res.time, x[:, j]) for j in range(x.shape[1])], axis=-1))
    return np.stack(rows)


@pytest.mark.parametrize("points", [37, 2001])  # fewer grid points than steps, and many per step
def test_outputs_on_a_given_grid_equal_each_runs_own_rows_resampled(points):
    ball = _Ball()
    gs = np.array([7.0, 9.81, 12.0])
    grid = np.linspace(-0.5, 4.5, points)  # points before t0 and past tf take the end values
    res = jx.simulate_batch(ball, (0.0, 4.0), param_batches={"g": gs}, recorded_signals={"x": ball.output_ports[0]},
                            time_grid=grid)
    np.testing.assert_array_equal(res.time, grid)
    np.testing.assert_allclose(res.outputs["x"], _resampled_single_runs(ball, (0.0, 4.0), "g", gs, grid),
                               rtol=0, atol=1e-9)
    assert res.outputs["x"].flags.writeable


def test_default_grid_is_member_zeros_own_times_with_two_rows_at_each_bounce():
    ball = _Ball()
    gs = np.array([9.81, 7.0, 12.0])
    res = jx.simulate_batch(ball, (0.0, 4.0), param_batches={"g": gs}, recorded_signals={"x": ball.output_ports[0]})
    single = jx.simulate(ball, ball.create_context(), (0.0, 4.0), recorded_signals={"x": ball.output_ports[0]})
    np.testing.assert_array_equal(res.time, single.time)
    assert res.num_samples[0] == len(single.time) and np.sum(np.diff(res.time) == 0) == 3  # three bounces by t=4
    # Member 0 on its own grid: its own rows, except that both grid points at a bounce take the
    # value after the reset (a grid point reads the last row at or before it, as a resampling does).
    own = np.asarray(single.outputs["x"]).copy()
    before = np.nonzero(np.diff(single.time) == 0)[0]
    own[before] = own[before + 1]
    np.testing.assert_allclose(res.outputs["x"][0], own, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.outputs["x"][1:], _resampled_single_runs(ball, (0.0, 4.0), "g", gs[1:], res.time),
                               rtol=0, atol=1e-9)


def test_time_grid_must_be_sorted_and_finite():
    diagram, blk = _diagram()
    for grid in ([0.0, 0.5, 0.2], [0.0, np.nan], []):
        with pytest.raises(errors.ParameterError, match="time_grid must be a non-empty, non-decreasing sequence"):
            jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"d.k": np.ones(2)},
                              recorded_signals={"x": blk.output_ports[0]}, time_grid=grid)


def test_large_batch_matches_the_closed_form_on_a_fine_grid():
    """64 members (the program compiled with XLA's defaults): x = x0 exp(-k t) on a grid of 400
    points, within linear interpolation's error between steps (h^2 k^2 x / 8, some 3e-4 here)."""
    diagram, blk = _diagram()
    k = np.linspace(0.2, 3.0, 64)
    grid = np.linspace(0.0, 2.0, 400)
    res = jx.simulate_batch(diagram, (0.0, 2.0), param_batches={"d.k": k}, recorded_signals={"x": blk.output_ports[0]},
                            options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12), time_grid=grid)
    exact = np.array([1.0, 2.0])[None, None, :] * np.exp(-k[:, None, None] * grid[None, :, None])
    np.testing.assert_allclose(res.outputs["x"], exact, rtol=0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(res.final_states[0].continuous_state), exact[:, -1], rtol=1e-9)
