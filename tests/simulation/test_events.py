"""Zero-crossing events and periodic updates in the hybrid loop."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ZenoError


class SineGuard(jx.LeafSystem):
    """Continuous state x = sin(t) (x' = cos t); counts crossings in its discrete... mode."""

    def __init__(self, direction: str, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([0.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()
        # state[1] counts events: each reset adds one.
        self.declare_zero_crossing(self._guard, self._count, direction=direction)

    def _ode(self, time, state):
        return jnp.array([jnp.cos(time), 0.0])

    def _guard(self, time, state):
        return state.continuous_state[0] - 0.5

    def _count(self, time, state):
        x = state.continuous_state
        return state.with_continuous_state(x.at[1].add(1.0))


def _event_times(direction: str, tf: float = 13.0):
    blk = SineGuard(direction)
    res = jx.simulate(blk, blk.create_context(), (0.0, tf), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"x": blk.output_ports[0]})
    t = res.time
    return t[1:][np.diff(t) == 0], res


@pytest.mark.parametrize(
    "direction, which",
    [("crosses_zero", "both"), ("positive_then_non_positive", "down"), ("negative_then_non_negative", "up"),
     ("none", "none")],
)
def test_each_direction(direction, which):
    up = np.array([np.pi / 6 + 2 * np.pi * k for k in range(3)])
    down = np.array([5 * np.pi / 6 + 2 * np.pi * k for k in range(2)])
    expected = {"both": np.sort(np.concatenate([up, down])), "up": up, "down": down, "none": np.array([])}[which]
    expected = expected[expected < 13.0]
    times, res = _event_times(direction)
    np.testing.assert_allclose(times, expected, atol=1e-9)
    assert float(res.context.continuous_state[1]) == len(expected)


def test_simultaneous_events_in_two_blocks():
    builder = jx.DiagramBuilder()
    a = builder.add(SineGuard("crosses_zero", name="a"))
    b = builder.add(SineGuard("negative_then_non_negative", name="b"))
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.0),
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    # Both blocks cross at pi/6 in the same step; both resets run.
    assert float(res.context[a.system_id].continuous_state[1]) == 2.0
    assert float(res.context[b.system_id].continuous_state[1]) == 1.0
    assert res.stats.event_counts == {"a.zc_0": 2, "b.zc_0": 1}


def test_event_right_after_a_discrete_update():
    """A guard on a discrete state fires at the tick that changes it."""

    class Latch(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_discrete_state(default_value=jnp.array(-1.0))
            self.declare_periodic_update(lambda t, s: jnp.where(t >= 0.35, 1.0, -1.0), period=0.1, offset=0.0)
            self.declare_continuous_state(default_value=0.0, ode=lambda t, s: 1.0)
            self.declare_zero_crossing(lambda t, s: s.discrete_state, self._mark,
                                       direction="negative_then_non_negative")
            self.declare_output_port(lambda t, s: s.continuous_state, requires_inputs=False)

        def _mark(self, t, s):
            return s.with_continuous_state(-100.0)

    blk = Latch()
    res = jx.simulate(blk, blk.create_context(), (0.0, 0.6), recorded_signals={"y": blk.output_ports[0]})
    # The update at t=0.4 flips the guard; the reset runs at that same time.
    k = int(np.argmin(res.outputs["y"]))
    assert abs(res.time[k] - 0.4) < 1e-12
    np.testing.assert_allclose(res.context.continuous_state, -100.0 + 0.2, atol=1e-9)


def test_terminal_event_stops_the_run():
    class Falling(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array([5.0, 0.0]),
                                          ode=lambda t, s: jnp.array([s.continuous_state[1], -9.81]))
            self.declare_zero_crossing(lambda t, s: s.continuous_state[0], direction="positive_then_non_positive",
                                       terminal=True)

    blk = Falling()
    res = jx.simulate(blk, blk.create_context(), (0.0, 10.0))
    assert abs(float(res.context.time) - np.sqrt(2 * 5.0 / 9.81)) < 1e-9


def test_chattering_model_raises_a_clear_error():
    class Chatter(jx.LeafSystem):
        """A ball with restitution 0.5: infinitely many bounces before t ~ 3 s."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]),
                                          ode=lambda t, s: jnp.array([s.continuous_state[1], -9.81]))
            self.declare_zero_crossing(lambda t, s: s.continuous_state[0],
                                       lambda t, s: s.with_continuous_state(
                                           jnp.array([0.0, -0.5 * s.continuous_state[1]])),
                                       direction="positive_then_non_positive", name="bounce")

    blk = Chatter(name="ball")
    zeno_time = np.sqrt(2 / 9.81) * (1 + 2 * 0.5 / (1 - 0.5))
    with pytest.raises(ZenoError, match=r"Zeno behaviour at t=.*event 'bounce' of Chatter 'ball'") as info:
        jx.simulate(blk, blk.create_context(), (0.0, 10.0))
    t_err = float(str(info.value).split("t=")[1].split(":")[0])
    assert abs(t_err - zeno_time) < 1e-6


def test_periodic_rates_do_not_drift():
    class Counter(jx.LeafSystem):
        def __init__(self, dt, **kwargs):
            super().__init__(**kwargs)
            self.declare_discrete_state(default_value=0.0)
            self.declare_periodic_update(lambda t, s: s.discrete_state + 1.0, period=dt)
            self.declare_output_port(lambda t, s: s.discrete_state, requires_inputs=False)

    builder = jx.DiagramBuilder()
    third = builder.add(Counter(1 / 3, name="third"))
    tenth = builder.add(Counter(0.1, name="tenth"))
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1000.0),
                      recorded_signals={"a": third.output_ports[0], "b": tenth.output_ports[0]})
    ctx = res.context
    # Updates at 0, 1/3, ..., 999+2/3 (3000 of them) and 0, 0.1, ..., 999.9 (10000); none at t_end.
    assert float(ctx[third.system_id].discrete_state) == 3000.0
    assert float(ctx[tenth.system_id].discrete_state) == 10000.0
    t = res.time
    ticks_third = t[1:][(np.diff(t) == 0) & (np.diff(res.outputs["a"]) == 1)]
    np.testing.assert_allclose(ticks_third, np.arange(3000) / 3, atol=1e-12 * 1000)
    # Coinciding ticks of the two rates (every 1 s) are one major step, not two.
    assert res.stats.major_steps == 3000 + 10000 - 1000


def test_tick_times_are_exact_grid_values():
    class Sampler(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_discrete_state(default_value=0.0)
            self.declare_periodic_update(lambda t, s: t, period=0.05)
            self.declare_output_port(lambda t, s: s.discrete_state, requires_inputs=False)

    blk = Sampler()
    res = jx.simulate(blk, blk.create_context(), (0.0, 2.0), recorded_signals={"y": blk.output_ports[0]})
    samples = np.unique(res.outputs["y"])
    expected = np.array([k / 20 for k in range(40)])  # correctly rounded k/20
    assert np.array_equal(samples, expected)


def test_absolute_time_updates_ignore_t0():
    class Edge(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_discrete_state(default_value=0.0)
            self.declare_periodic_update(lambda t, s: t, period=np.inf, offset=1.0, absolute_time=True)
            self.declare_periodic_update(lambda t, s: s.discrete_state, period=0.5, offset=0.25, absolute_time=True)

    blk = Edge()
    res = jx.simulate(blk, blk.create_context(), (0.6, 3.0))
    assert float(res.context.discrete_state) == 1.0  # fired at absolute t = 1, not at 1.6
    assert res.stats.major_steps == 1 + 5  # one-shot + updates at 0.75, 1.25, ..., 2.75
    res = jx.simulate(blk, blk.create_context(), (1.5, 3.0))
    assert float(res.context.discrete_state) == 0.0  # a one-shot in the past never fires


def test_cascaded_events_fire_in_the_same_instant():
    class Flip(jx.LeafSystem):
        """Mode flips when its input crosses 0.5; outputs the mode."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_input_port()
            self.declare_default_mode(0)
            self.declare_zero_crossing(lambda t, s, u: u - 0.5, start_mode=0, end_mode=1,
                                       direction="negative_then_non_negative")
            self.declare_output_port(lambda t, s, u: s.mode.astype(float), requires_inputs=False)

    class Ramp(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_output_port(lambda t, s: t, requires_inputs=False)

    builder = jx.DiagramBuilder()
    ramp = builder.add(Ramp(name="ramp"))
    first, second = builder.add(Flip(name="first"), Flip(name="second"))
    builder.connect(ramp.output_ports[0], first.input_ports[0])
    builder.connect(first.output_ports[0], second.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0), recorded_signals={"m": second.output_ports[0]})
    k = int(np.argmax(res.outputs["m"]))
    assert abs(res.time[k] - 0.5) < 1e-9  # the second flip happens at the first one's instant
    assert res.stats.event_counts == {"first.zc_0": 1, "second.zc_0": 1}


class SampledDelay(jx.LeafSystem):
    """y[k] = x[k] (sampled output), x[k+1] = u[k]: a unit delay written the two-phase way."""

    def __init__(self, dt, x0=0.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_discrete_state(default_value=x0)
        self.declare_output_port(lambda t, s, u: s.discrete_state, period=dt, default_value=x0,
                                 requires_inputs=False)
        self.declare_periodic_update(lambda t, s, u: u, period=dt)


class PlusOne(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u: u + 1.0, requires_inputs=True)


def test_discrete_loop_through_a_delay_has_one_sample_of_delay():
    builder = jx.DiagramBuilder()
    delay, inc = builder.add(SampledDelay(1.0, name="delay"), PlusOne(name="inc"))
    builder.connect(delay.output_ports[0], inc.input_ports[0])
    builder.connect(inc.output_ports[0], delay.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 5.5), recorded_signals={"y": delay.output_ports[0]})
    held = [float(res.query(k + 0.5, "y")) for k in range(5)]
    assert held == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_chain_at_one_rate_sees_this_ticks_values():
    """Clock -> sampled delay -> sampled delay: the second sees the first's new y[k]."""

    class Clock(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_output_port(lambda t, s: t, requires_inputs=False)

    class Sampler(jx.LeafSystem):
        """y[k] = u[k] (sample-and-hold with direct feedthrough at the tick)."""

        def __init__(self, dt, **kwargs):
            super().__init__(**kwargs)
            self.declare_input_port()
            self.declare_output_port(lambda t, s, u: u, period=dt, default_value=-1.0)

    builder = jx.DiagramBuilder()
    clock = builder.add(Clock(name="clock"))
    a, b = builder.add(Sampler(0.5, name="a"), Sampler(0.5, name="b"))
    builder.connect(clock.output_ports[0], a.input_ports[0])
    builder.connect(a.output_ports[0], b.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 2.2), recorded_signals={"b": b.output_ports[0]})
    assert [float(res.query(t, "b")) for t in (0.25, 0.75, 1.25, 1.75)] == [0.0, 0.5, 1.0, 1.5]


def test_discrete_loop_without_delay_is_reported():
    builder = jx.DiagramBuilder()

    class Sampler(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_input_port()
            self.declare_output_port(lambda t, s, u: u + 1.0, period=1.0, default_value=0.0)

    a, b = builder.add(Sampler(name="a"), Sampler(name="b"))
    builder.connect(a.output_ports[0], b.input_ports[0])
    builder.connect(b.output_ports[0], a.input_ports[0])
    diagram = builder.build()
    with pytest.raises(jx.JaxonomyError, match="depends on itself within one tick"):
        jx.simulate(diagram, diagram.create_context(), (0.0, 2.0))


class JumpGuard(jx.LeafSystem):
    """x' = 1 beside a guard of time alone that jumps from +1 to -1 at t_jump
    (no root for the secant steps to converge to: the search must bisect)."""

    def __init__(self, t_jump, direction, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([0.0, 0.0]), ode=lambda t, s: jnp.array([1.0, 0.0]))
        self.declare_continuous_state_output()
        self.declare_zero_crossing(lambda t, s: jnp.where(t < t_jump, 1.0, -1.0),
                                   lambda t, s: s.with_continuous_state(s.continuous_state.at[1].add(1.0)),
                                   direction=direction)


@pytest.mark.parametrize("direction", ["crosses_zero", "positive_then_non_positive", "edge_detection"])
def test_a_guard_that_jumps_is_located_to_the_rounding_of_time(direction):
    t_jump = 1 / 3 + 0.1
    blk = JumpGuard(t_jump, direction)
    res = jx.simulate(blk, blk.create_context(), (0.0, 1.0), recorded_signals={"x": blk.output_ports[0]})
    jumps = res.time[1:][np.diff(res.time) == 0]
    assert res.stats.events == 1 and len(jumps) == 1
    # On the triggered side, a few ulps late at most (an edge is then moved a few ulps
    # further in, so every later evaluation sees the jump).
    assert t_jump <= jumps[0] <= t_jump + 16 * np.spacing(t_jump)


def test_an_event_at_time_zero_plus_is_located_without_running_out_the_search():
    """Near t = 0 a few ulps of time are below the step fraction's resolution: the
    search stops at adjacent step fractions instead."""
    blk = JumpGuard(1e-300, "crosses_zero")
    res = jx.simulate(blk, blk.create_context(), (0.0, 1.0), recorded_signals={"x": blk.output_ports[0]})
    jumps = res.time[1:][np.diff(res.time) == 0]
    assert res.stats.events == 1 and 1e-300 <= jumps[0] < 1e-12
