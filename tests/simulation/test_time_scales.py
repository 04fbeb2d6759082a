"""Guards that depend on time through their inputs are not skipped by long steps.

Each model's only continuous state integrates something piecewise constant, so
the error control alone would take one step over the whole run; the switching
times are compared with their closed forms."""

from __future__ import annotations

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import Chirp, Comparator, Constant, Integrator, Relay, Saturate, Sine
from jaxonomy.library.base import SourceBlock
from jaxonomy.simulation.time_scales import guard_signal_sources
from jaxonomy.framework.plan import get_plan


def _stops_at(times, expected, tol=1e-9):
    times = np.asarray(times)
    for t in expected:
        assert np.min(np.abs(times - t)) < tol, (t, times)


def test_relay_on_a_sine_reads_on_for_two_pi_over_ten_seconds():
    b = jx.DiagramBuilder()
    s = b.add(Sine(name="s"))
    r = b.add(Relay(0.5, -0.5, 1.0, 0.0, 0.0, name="r"))
    on = b.add(Integrator(0.0, name="on"))
    b.connect(s.output_ports[0], r.input_ports[0])
    b.connect(r.output_ports[0], on.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 10.0), recorded_signals={"r": r.output_ports[0]})
    # On at sin t = 0.5 rising (pi/6 + 2 pi k), off at sin t = -0.5 falling (7 pi/6 + 2 pi k).
    switches = [np.pi / 6, 7 * np.pi / 6, 2 * np.pi + np.pi / 6, 2 * np.pi + 7 * np.pi / 6]
    assert float(res.context[on.system_id].continuous_state) == pytest.approx(2 * np.pi, abs=1e-9)
    _stops_at(res.time, switches)
    # The sine is what caps the steps (it feeds the relay's guards).
    plan = get_plan(d)
    assert [plan.leaves[i].name for i in guard_signal_sources(plan)] == ["s"]


def test_comparator_on_a_chirp_switches_at_its_zero_crossings():
    f0, f1, stop, tf = 0.2, 2.0, 10.0, 10.0
    b = jx.DiagramBuilder()
    c = b.add(Chirp(f0, f1, stop, name="c"))
    zero = b.add(Constant(0.0, name="zero"))
    cmp_ = b.add(Comparator(operator=">", name="cmp"))
    high = b.add(Integrator(0.0, name="high"))
    b.connect(c.output_ports[0], cmp_.input_ports[0])
    b.connect(zero.output_ports[0], cmp_.input_ports[1])
    b.connect(cmp_.output_ports[0], high.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, tf), recorded_signals={"cmp": cmp_.output_ports[0]})
    # cos(2 pi phi(t)) with phi = f0 t + k t^2 / 2 crosses zero where phi = 1/4 + m/2.
    k = (f1 - f0) / stop
    phi_end = f0 * tf + 0.5 * k * tf**2
    m = np.arange(int(np.floor((phi_end - 0.25) * 2)) + 1)
    roots = (-f0 + np.sqrt(f0**2 + 2 * k * (0.25 + m / 2))) / k
    edges = np.concatenate([[0.0], roots, [tf]])
    time_high = np.sum(np.diff(edges)[::2])  # positive from t = 0 to the first root, then every other interval
    assert len(roots) == 22
    _stops_at(res.time, roots)
    assert float(res.context[high.system_id].continuous_state) == pytest.approx(time_high, abs=1e-9)


def test_saturation_entered_and_left_inside_one_long_step():
    b = jx.DiagramBuilder()
    s = b.add(Sine(name="s"))
    sat = b.add(Saturate(upper_limit=0.9, lower_limit=-0.9, name="sat"))
    clock = b.add(Integrator(0.0, name="clock"))
    one = b.add(Constant(1.0, name="one"))
    b.connect(s.output_ports[0], sat.input_ports[0])
    b.connect(one.output_ports[0], clock.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 10.0), recorded_signals={"y": sat.output_ports[0]})
    a = np.arcsin(0.9)
    kinks = [t for k in range(4) for t in (a + k * np.pi, np.pi - a + k * np.pi) if t < 10.0]
    _stops_at(res.time, kinks)
    # At each kink the output is at the limit.
    for t in kinks:
        idx = np.argmin(np.abs(res.time - t))
        assert abs(abs(float(res.outputs["y"][idx])) - 0.9) < 1e-9


def test_user_sources_take_a_time_scale_and_constant_guards_are_not_capped():
    b = jx.DiagramBuilder()
    u = b.add(SourceBlock(lambda t: 1.0 + 0.0 * t, time_scale=0.5, name="u"))
    r = b.add(Relay(0.5, -0.5, 1.0, 0.0, 0.0, name="r"))
    b.connect(u.output_ports[0], r.input_ports[0])
    d = b.build()
    plan = get_plan(d)
    assert [plan.leaves[i].name for i in guard_signal_sources(plan)] == ["u"]
    with pytest.raises(ParameterError, match=r"SourceBlock 'bad': time_scale=0 must be a positive time"):
        SourceBlock(lambda t: t, time_scale=0, name="bad")
    # A bouncing ball's guard reads its state only: no source caps its steps.
    ball = jx.library.BouncingBall(name="ball")
    assert guard_signal_sources(get_plan(ball)) == ()
