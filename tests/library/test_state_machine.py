"""StateMachine: located switching times (agnostic), a discrete counter against Python, error messages."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import BuildError, ParameterError
from jaxonomy.library.base import SourceBlock
from jaxonomy.library.expression import ExpressionError
from jaxonomy.library.state_machine import StateMachine, StateMachineBuilder


def thermostat(**build):
    sm = StateMachineBuilder()
    sm.add_state("off", on_exit=["trace = 1"])
    sm.add_state("on", on_entry=["trace = 10 * trace + 3", "n_on = n_on + 1"])
    sm.set_initial_state("off")
    sm.add_transition("off", "on", guard="temp < 19", actions=["heater = 1", "trace = 10 * trace + 2"])
    sm.add_transition("on", "off", guard="temp > 21", actions=["heater = 0"])
    return sm.build(name="thermostat", **build)


def test_thermostat_switches_at_the_analytic_crossings():
    builder = jx.DiagramBuilder()
    temp = builder.add(SourceBlock(lambda t: 20.0 + 3.0 * jnp.sin(t), name="temp"))
    sm = builder.add(thermostat())
    assert [p.name for p in sm.input_ports] == ["temp"]
    assert [p.name for p in sm.output_ports] == ["active_state", "heater", "n_on", "trace"]
    energy = builder.add(jx.library.Integrator(0.0, name="energy"))  # time spent heating
    builder.connect(temp.output_ports[0], sm.input_ports[0])
    builder.connect(sm.output_ports[1], energy.input_ports[0])
    diagram = builder.build()
    recorded = {name: sm.output_ports[k] for k, name in enumerate(["active", "heater", "n_on", "trace"])}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 12.0), recorded_signals=recorded,
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))

    # 20 + 3 sin t falls through 19 at pi + asin(1/3) (+ 2 pi k) and rises through 21 at 2 pi + asin(1/3).
    a = np.arcsin(1.0 / 3.0)
    on_times = [np.pi + a, 3 * np.pi + a]
    off_times = [2 * np.pi + a]
    t = np.asarray(res.time)
    heater = np.asarray(res.outputs["heater"])
    switches = t[1:][np.diff(heater) != 0]
    np.testing.assert_allclose(switches, np.sort(on_times + off_times), atol=1e-8)
    assert heater[-1] == 1.0 and np.asarray(res.outputs["active"])[-1] == 1
    assert np.asarray(res.outputs["n_on"])[-1] == 2.0
    # on_exit(off) -> transition actions -> on_entry(on)
    assert np.asarray(res.outputs["trace"])[-1] == 123.0
    heating = (off_times[0] - on_times[0]) + (12.0 - on_times[1])
    assert float(np.asarray(res.context[energy.system_id].continuous_state)) == pytest.approx(heating, abs=1e-7)


def counter():
    sm = StateMachineBuilder()
    sm.add_state("up", on_entry=["entries = entries + 1"])
    sm.add_state("down")
    sm.set_initial_state("up")
    # Priority: the first transition whose guard holds is taken.
    sm.add_transition("up", "down", guard="count >= limit")
    sm.add_transition("up", "up", guard="count < limit", actions=["count = count + step"])
    sm.add_transition("down", "up", guard="count <= 0 or reset > 0.5", actions=["count = 0"])
    sm.add_transition("down", "down", guard="1 if count > 0 else 0", actions=["count = count - 1"])
    return sm


def reference_counter(limit, steps, resets):
    """The same machine in plain Python: the first tick enters 'up', later ticks take one transition."""
    state, count, entries = 0, 0.0, 1.0
    out = [(state, count, entries)]
    for step, reset in zip(steps[1:], resets[1:]):
        if state == 0:
            if count >= limit:
                state = 1
            else:
                count += step
                entries += 1  # self-transition: exit and enter again
        elif count <= 0 or reset > 0.5:
            state, count, entries = 0, 0.0, entries + 1
        elif count > 0:
            count -= 1
        out.append((state, count, entries))
    return np.asarray(out)


def test_discrete_counter_matches_a_python_reference():
    dt = 0.5
    builder = jx.DiagramBuilder()
    sm = builder.add(counter().build(name="counter", time_mode="discrete", dt=dt))
    assert [p.name for p in sm.input_ports] == ["limit", "reset", "step"]
    assert [p.name for p in sm.output_ports] == ["active_state", "count", "entries"]
    limit = builder.add(SourceBlock(lambda t: 3.0, name="limit"))
    reset = builder.add(SourceBlock(lambda t: jnp.where((t > 7.2) & (t < 7.8), 1.0, 0.0), name="reset"))
    step = builder.add(SourceBlock(lambda t: 1.0 + jnp.floor(t / 10.0), name="step"))
    for k, src in enumerate((limit, reset, step)):
        builder.connect(src.output_ports[0], sm.input_ports[k])
    diagram = builder.build()
    t_end = 15.0
    res = jx.simulate(diagram, diagram.create_context(), (0.0, t_end),
                      recorded_signals={"active": sm.output_ports[0], "count": sm.output_ports[1],
                                        "entries": sm.output_ports[2]})
    ticks = np.arange(int(t_end / dt)) * dt
    ref = reference_counter(3.0, 1.0 + np.floor(ticks / 10.0), np.where((ticks > 7.2) & (ticks < 7.8), 1.0, 0.0))
    mid = np.searchsorted(res.time, ticks + 0.5 * dt, side="right") - 1
    got = np.stack([np.asarray(res.outputs[k])[mid] for k in ("active", "count", "entries")], axis=1)
    np.testing.assert_array_equal(got, ref)
    assert len(set(ref[:, 0])) == 2 and ref[:, 1].max() >= 3  # both states and the limit were reached


@pytest.mark.parametrize(
    "make, error, words",
    [
        (lambda sm: sm.add_transition("a", "b", guard=lambda x: x > 1), TypeError,
         ["add_transition", "guard", "string"]),
        (lambda sm: sm.add_transition("a", "b", guard="x > 1", actions=[lambda: 0]), TypeError,
         ["add_transition", "actions"]),
        (lambda sm: sm.add_state("c", on_entry=print), TypeError, ["add_state", "on_entry"]),
        (lambda sm: sm.add_state("a"), BuildError, ["'a' already exists"]),
        (lambda sm: sm.add_state("c", parent="a"), BuildError, ["hierarchical", "parent='a'"]),
        (lambda sm: sm.add_transition("a", "zz", guard="x > 1"), BuildError, ["unknown state 'zz'", "'a', 'b'"]),
        (lambda sm: sm.set_initial_state("q"), BuildError, ["unknown state 'q'"]),
        (lambda sm: (sm.add_transition("a", "b", guard="x > 1 and y < 2"), sm.build()), ExpressionError,
         ["'a' -> 'b'", "single comparison", "time_mode='discrete'"]),
        (lambda sm: (sm.add_transition("a", "b", guard="x != 1"), sm.build()), ExpressionError, ["'!='"]),
        (lambda sm: (sm.add_transition("a", "b", guard="x > 1", actions=["y += 1"]), sm.build()), ExpressionError,
         ["'y += 1'", "name = expression"]),
        (lambda sm: (sm.add_transition("a", "b", guard="x.real > 1"), sm.build(time_mode="discrete", dt=0.1)),
         ExpressionError, ["attribute access"]),
        (lambda sm: (sm.add_transition("a", "b", guard="__import__('os') > 1"), sm.build(time_mode="discrete",
                                                                                        dt=0.1)),
         ExpressionError, ["'__import__' is not allowed"]),
        (lambda sm: (sm.add_transition("a", "b", guard="x > 1", actions=["active_state = 1"]), sm.build()),
         ParameterError, ["'active_state' is reserved"]),
        (lambda sm: sm.build(time_mode="discrete"), ParameterError, ["StateMachine 'state_machine'", "needs a period"]),
        (lambda sm: sm.build(time_mode="sampled", dt=0.1), ParameterError, ["time_mode='sampled'", "agnostic"]),
        (lambda sm: sm.build(dt=0.1), ParameterError, ["dt=0.1", "only used with time_mode='discrete'"]),
    ],
)
def test_errors_name_the_method_and_what_to_do(make, error, words):
    sm = StateMachineBuilder()
    sm.add_state("a")
    sm.add_state("b")
    sm.set_initial_state("a")
    with pytest.raises(error) as info:
        make(sm)
    for word in words:
        assert word in str(info.value)


def test_build_without_states_or_initial_state_says_what_to_call():
    with pytest.raises(BuildError, match="add_state"):
        StateMachineBuilder().build()
    sm = StateMachineBuilder()
    sm.add_state("a")
    with pytest.raises(BuildError, match="set_initial_state"):
        sm.build()
    with pytest.raises(ParameterError, match="StateMachineBuilder.data"):
        StateMachine({"states": []})
