"""`SimulatorOptions(record_event_times=True)` and `SimulationResults.event_times` (API-GAPS §3).

Checked against closed forms: a bouncing ball dropped from h0 at rest bounces first at t1 = sqrt(2 h0 / g),
then every 2 t1 e^k later; a Comparator of sin(w t) against 0.3 switches at asin(0.3) / w, (pi - asin(0.3)) / w,
and so on every 2 pi / w.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
import jaxonomy.library as L
from jaxonomy.framework.errors import OptionsError
from jaxonomy.simulation.event_log import EventTimes

G, E, H0 = 9.81, 0.8, 5.0
OPTS = jx.SimulatorOptions(record_event_times=True, rtol=1e-10, atol=1e-12)


def _bounces(h0: float, tf: float) -> np.ndarray:
    t1 = np.sqrt(2 * h0 / G)
    times = t1 + np.concatenate([[0.0], np.cumsum(2 * t1 * E ** np.arange(1, 60))])
    return times[times < tf]


def _switches(w: float, level: float, tf: float) -> np.ndarray:
    a = np.arcsin(level)
    k = np.arange(0, 10)
    times = np.sort(np.concatenate([a / w + 2 * np.pi * k / w, (np.pi - a) / w + 2 * np.pi * k / w]))
    return times[times < tf]


def _ball(h0: float = H0, name: str = "ball"):
    return L.BouncingBall(g=G, e=E, x0=(h0, 0.0), name=name)


def _comparator_diagram(builder=None, w: float = 2.0):
    bld = builder or jx.DiagramBuilder()
    sine = bld.add(L.Sine(frequency=w, name="sine"))
    level = bld.add(L.Constant(0.3, name="level"))
    cmp = bld.add(L.Comparator(operator=">", name="cmp"))
    bld.connect(sine.output_ports[0], cmp.input_ports[0])
    bld.connect(level.output_ports[0], cmp.input_ports[1])
    return bld


def test_bounce_times_match_the_closed_form():
    ball = _ball()
    res = jx.simulate(ball, ball.create_context(), (0.0, 8.0), options=OPTS)
    assert isinstance(res.event_times, EventTimes) and list(res.event_times) == [0]
    assert res.event_times.dropped == 0
    np.testing.assert_allclose(res.event_times[0], _bounces(H0, 8.0), rtol=0, atol=1e-9)
    assert len(res.event_times[0]) == res.stats.event_counts["ball.bounce"]


def test_comparator_on_a_sine_and_keys_by_event_index():
    """A diagram with a ball and a comparator: one key per entry of diagram.zero_crossing_events.events, each
    with that event's times."""
    bld = _comparator_diagram()
    bld.add(_ball())
    diagram = bld.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 8.0), options=OPTS)
    events = diagram.zero_crossing_events.events
    assert sorted(res.event_times) == list(range(len(events))) and len(events) == 2
    by_name = {events[k].name: res.event_times[k] for k in res.event_times}
    np.testing.assert_allclose(by_name["bounce"], _bounces(H0, 8.0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(by_name["level"], _switches(2.0, 0.3, 8.0), rtol=0, atol=1e-9)


def test_off_or_without_events_gives_none():
    ball = _ball()
    assert jx.simulate(ball, ball.create_context(), (0.0, 1.0)).event_times is None
    bld = jx.DiagramBuilder()
    bld.add(L.Sine(name="s"))
    plain = bld.build()
    assert jx.simulate(plain, plain.create_context(), (0.0, 1.0), options=OPTS).event_times is None


def test_a_full_log_counts_and_warns_what_did_not_fit():
    ball = _ball()
    with pytest.warns(UserWarning, match=r"record_event_times: 2 zero-crossing event\(s\) fired after the event log "
                                         r"of 3 entries was full.*max_event_times"):
        res = jx.simulate(ball, ball.create_context(), (0.0, 6.0), options=OPTS.replace(max_event_times=3))
    exact = _bounces(H0, 6.0)
    assert len(exact) == 5
    np.testing.assert_allclose(res.event_times[0], exact[:3], rtol=0, atol=1e-9)
    assert res.event_times.dropped == 2


def test_under_jit_and_vmap():
    """Fixed shapes under a trace: (max_event_times,) per event, the times first and NaN after. Over [0, 5]
    (a ball from 2 m comes to rest, Zeno, at 5.75 s)."""
    ball = _ball()
    opts = OPTS.replace(max_event_times=16)

    def times(h0):
        ctx = ball.create_context().with_continuous_state(jnp.stack([h0, 0.0]))
        return jx.simulate(ball, ctx, (0.0, 5.0), options=opts).event_times[0]

    one = jax.jit(times)(jnp.asarray(H0))
    exact = _bounces(H0, 5.0)
    assert one.shape == (16,)
    np.testing.assert_allclose(one[:len(exact)], exact, rtol=0, atol=1e-9)
    assert np.all(np.isnan(one[len(exact):]))
    both = jax.vmap(times)(jnp.asarray([H0, 2.0]))
    for row, h0 in zip(np.asarray(both), (H0, 2.0)):
        exact = _bounces(h0, 5.0)
        np.testing.assert_allclose(row[:len(exact)], exact, rtol=0, atol=1e-9)
        assert np.all(np.isnan(row[len(exact):]))


def test_a_full_log_warns_under_jit_too():
    ball = _ball()
    run = jax.jit(lambda h0: jx.simulate(ball, ball.create_context().with_continuous_state(jnp.stack([h0, 0.0])),
                                         (0.0, 6.0), options=OPTS.replace(max_event_times=3)).event_times[0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = jax.block_until_ready(run(jnp.asarray(H0)))
        jax.effects_barrier()
    assert any("2 zero-crossing event(s)" in str(w.message) for w in caught)
    np.testing.assert_allclose(out, _bounces(H0, 6.0)[:3], rtol=0, atol=1e-9)


def test_options_are_checked():
    with pytest.raises(OptionsError, match="max_event_times must be a positive integer, got 0"):
        jx.SimulatorOptions(record_event_times=True, max_event_times=0)
    with pytest.raises(OptionsError, match="record_event_times must be True or False, got 'yes'"):
        jx.SimulatorOptions(record_event_times="yes")
