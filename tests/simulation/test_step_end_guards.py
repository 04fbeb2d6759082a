"""Step-end guards (`declare_zero_crossing(..., at_step_end=True)`): read once per accepted step, at its end.

A decay x' = -x, x(0) = 1, with a step-end guard x - 0.5 whose reset adds 1 to x: the event must come at
the end of the first accepted step that ends with x <= 0.5 (not where x = 0.5), once, and the trajectory
between events is the closed form from the recorded event state. A second, located guard t - 0.3 has its
event found by the search to the rounding of time. The step-end guard logs every time it is evaluated
(`jax.debug.callback`), so the tests can check it is read at step ends and event points only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx

OPTS = jx.SimulatorOptions(rtol=1e-8, atol=1e-10)


class Decay(jx.LeafSystem):
    """x' = -x with a step-end guard x - 0.5 (reset: x += 1) and, optionally, a located guard t - t_mark."""

    def __init__(self, log: list, t_mark: float | None = None, direction: str = "positive_then_non_positive",
                 **kwargs):
        super().__init__(**kwargs)
        self.log, self.direction = log, direction
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()
        self.declare_zero_crossing(self._guard, self._bump, direction=direction, at_step_end=True,
                                   name="below_half")
        if t_mark is not None:
            self.declare_zero_crossing(lambda t, s: t - t_mark, self._mark, direction="negative_then_non_negative",
                                       name="mark")

    def _ode(self, time, state):
        return jnp.array([-state.continuous_state[0], 0.0])

    def _guard(self, time, state):
        jax.debug.callback(lambda t: self.log.append(float(t)), time)
        x = state.continuous_state[0]
        if self.direction == "edge_detection":  # a level: 1 at or below 0.5
            return jnp.where(x <= 0.5, 1.0, 0.0)
        return x - 0.5

    def _bump(self, time, state):
        return state.with_continuous_state(state.continuous_state.at[0].add(1.0))

    def _mark(self, time, state):
        return state.with_continuous_state(state.continuous_state.at[1].add(1.0))


def _run(blk, tf=3.0, options=OPTS):
    return jx.simulate(blk, blk.create_context(), (0.0, tf), options=options,
                       recorded_signals={"x": blk.output_ports[0]})


def _jumps(res):
    """(time, x before, x after) of each recorded jump of x[0] upwards (the bumps)."""
    t, x = np.asarray(res.time), np.asarray(res.outputs["x"])[:, 0]
    k = np.nonzero((np.diff(t) == 0) & (np.diff(x) > 0.5))[0]
    return t[k], x[k], x[k + 1]


def test_the_event_is_at_the_end_of_the_accepted_step_that_crosses():
    log: list = []
    blk = Decay(log)
    res = _run(blk)
    t, x = np.asarray(res.time), np.asarray(res.outputs["x"])[:, 0]
    times, before, after = _jumps(res)
    assert len(times) >= 2 and list(res.stats.event_counts.values()) == [len(times)]
    ends = np.unique(t)
    starts = [ends[ends < te][-1] for te in times]
    x_start = [x[np.nonzero(t == s)[0][-1]] for s in starts]
    # Each event ends the first accepted step whose end has x <= 0.5; the step started above 0.5.
    assert np.all(np.asarray(x_start) > 0.5) and np.all(before <= 0.5)
    assert times[0] > np.log(2.0) + 1e-6  # not located at x = 0.5
    np.testing.assert_allclose(after, before + 1.0, rtol=0, atol=1e-15)  # applied once per event
    # The trajectory is the closed form from each event's state: x = x_e exp(-(t - t_e)).
    seg = [(0.0, 1.0)] + list(zip(times, after))
    which = np.searchsorted(times, t, side="right")
    t_e = np.asarray([seg[k][0] for k in which])
    x_e = np.asarray([seg[k][1] for k in which])
    post = np.ones_like(t, dtype=bool)
    post[np.nonzero(np.diff(t) == 0)[0]] = False  # the rows before each jump belong to the earlier segment
    np.testing.assert_allclose(x[post], (x_e * np.exp(-(t - t_e)))[post], rtol=1e-6, atol=0)


def test_the_guard_is_read_at_step_ends_only():
    """Never inside a step (probes), nor during the event search of the located guard t - 0.3, nor at
    rejected attempts: every evaluation is at an accepted step's end, where the start and event points (which
    end a step cut short) see more than one. The one other point is the end of the attempt that the located
    event then cut short: its guard values are read before the crossing is known, and discarded."""
    log: list = []
    blk = Decay(log, t_mark=0.3)
    res = _run(blk, options=OPTS.replace(max_minor_step_size=0.2))
    t = np.asarray(res.time)
    ends = np.unique(t)
    assert len(ends) - 1 == res.stats.accepted_steps
    asked = np.asarray(log)
    events = t[1:][np.diff(t) == 0]
    for end in ends[1:]:
        assert np.sum(asked == end) == 1 or end in events
    cut = asked[~np.isin(asked, ends)]
    assert len(cut) == 1 and 0.3 < cut[0] <= 0.5
    # The located event is found by the search, to the rounding of time.
    mark = events[np.abs(events - 0.3) < 1e-6]
    assert len(mark) == 1 and abs(mark[0] - 0.3) < 1e-12
    assert float(res.context.continuous_state[1]) == 1.0


def test_step_end_event_together_with_a_located_event():
    """A step cut short by the located event ends there: a step-end guard that changed over that shortened
    step fires at the same instant. At rtol 1e-3 a step starting at t = 0.668 (x = 0.51) would end past the
    mark t = 0.9; it is cut at 0.9, where x = exp(-0.9) < 0.5, and both events fire there, once each."""
    log: list = []
    blk = Decay(log, t_mark=0.9)
    res = _run(blk, tf=1.0, options=OPTS.replace(rtol=1e-3, atol=1e-6))
    ends = np.unique(np.asarray(res.time))
    before = ends[ends < 0.9][-1]
    assert np.exp(-before) > 0.5 and abs(ends[ends >= 0.9][0] - 0.9) < 1e-12  # the setting described above
    times, below, after = _jumps(res)
    assert len(times) == 1 and abs(times[0] - 0.9) < 1e-12
    np.testing.assert_allclose(below, np.exp(-0.9), rtol=1e-3)
    assert res.stats.event_counts == {"Decay.below_half": 1, "Decay.mark": 1}


def test_under_jit_and_vmap():
    """The same events under `jax.jit` and `jax.vmap` over the initial state."""
    log: list = []
    blk = Decay(log)
    host = _run(blk)
    ctx = blk.create_context()

    @jax.jit
    def final(x0):
        c = ctx.with_continuous_state(jnp.stack([x0, 0.0]))
        return jx.simulate(blk, c, (0.0, 3.0), options=OPTS).context.continuous_state[0]

    np.testing.assert_allclose(final(1.0), host.context.continuous_state[0], rtol=1e-12)
    batched = jax.vmap(final)(jnp.asarray([1.0, 0.8]))
    np.testing.assert_allclose(batched[0], host.context.continuous_state[0], rtol=1e-12)
    # From 0.8 the first step end below 0.5 comes earlier; the result is still a decay from a bump.
    assert 0.0 < float(batched[1]) < 1.5


@pytest.mark.parametrize("direction", ["crosses_zero", "edge_detection"])
def test_other_directions(direction):
    """Any direction works: `crosses_zero` on x - 0.5, or `edge_detection` on a level (1 at or below 0.5),
    fires at the same step ends as the downward crossing (the bump lifts x to above 1, and the guard's
    rise back across 0.5 at the bump is after the reset, which is not a crossing of a step)."""
    ref = _jumps(_run(Decay([])))
    got = _jumps(_run(Decay([], direction=direction)))
    np.testing.assert_array_equal(got[0], ref[0])
