"""ModelicaFMUME (model exchange, our solvers and event search) against closed forms, our native blocks
and fmpy.simulate_fmu (CVode)."""

from __future__ import annotations

import fmpy
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import jaxonomy as jx
from jaxonomy.fmi import ModelicaFMUME
from jaxonomy.framework.errors import BlockInitializationError
from jaxonomy.library import Ramp, Step, VanDerPol

TIGHT = jx.SimulatorOptions(rtol=1e-8, atol=1e-10)
VERSIONS = ["fmi2", pytest.param("fmi3", marks=pytest.mark.slow)]


def _run(blk, tf, names, options=TIGHT):
    ports = {p.name: p for p in blk.output_ports}
    return jx.simulate(blk, blk.create_context(), (0.0, tf), options=options,
                       recorded_signals={n: ports[n] for n in names})


def _fmpy(path, tf, names):
    return fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                             stop_time=tf, output_interval=tf / 2000, output=names)


def _at(ref, name, times):
    """fmpy's output on its fine grid, read at our step times (cubic: error far below the tolerances)."""
    return CubicSpline(ref["time"], ref[name])(times)


@pytest.mark.parametrize("version", VERSIONS)
def test_dahlquist_matches_the_closed_form_and_fmpy(fmu, version):
    path = fmu(version, "Dahlquist")
    blk = ModelicaFMUME(path, name="dq", parameters={"k": 0.7})
    res = _run(blk, 10.0, ["x"])
    np.testing.assert_allclose(res.outputs["x"], np.exp(-0.7 * res.time), rtol=0, atol=1e-6)
    ref = fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                            stop_time=10.0, output_interval=0.005, output=["x"], start_values={"k": 0.7})
    np.testing.assert_allclose(res.outputs["x"], _at(ref, "x", res.time), rtol=0, atol=1e-6)


@pytest.mark.parametrize("version", VERSIONS)
def test_bouncing_ball_bounces_at_the_closed_form_times(fmu, version):
    path = fmu(version, "BouncingBall")
    blk = ModelicaFMUME(path, name="bb")
    res = _run(blk, 2.0, ["h", "v"])
    v = np.asarray(res.outputs["v"])
    jumps = np.nonzero(np.diff(v) > 0.1)[0]
    g, e, h0 = 9.81, 0.7, 1.0
    t1 = np.sqrt(2 * h0 / g)
    expected = t1 + np.concatenate([[0.0], np.cumsum(2 * e ** np.arange(1, 8) * g * t1 / g)])
    expected = expected[expected < 2.0]
    assert len(jumps) == len(expected) >= 4
    np.testing.assert_allclose(res.time[jumps], expected, rtol=0, atol=1e-9)
    # Our event search against fmpy's (CVode with its root finding, no closed form there): the same bounces.
    ref = _fmpy(path, 2.0, ["h", "v"])
    ref_jumps = ref["time"][np.nonzero(np.diff(ref["v"]) > 0.1)[0]]
    np.testing.assert_allclose(res.time[jumps], ref_jumps, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_stair_counts_at_whole_seconds(fmu, version):
    blk = ModelicaFMUME(fmu(version, "Stair"), name="st")
    res = _run(blk, 5.5, ["counter"])
    c = np.asarray(res.outputs["counter"])
    steps = np.nonzero(np.diff(c))[0]
    np.testing.assert_allclose(res.time[steps], [1, 2, 3, 4, 5], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.time[steps + 1], [1, 2, 3, 4, 5], rtol=0, atol=1e-9)
    assert c[0] == 1 and c[-1] == 6


@pytest.mark.slow
@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_van_der_pol_matches_our_native_block_and_fmpy(fmu, version):
    path = fmu(version, "VanDerPol")
    blk = ModelicaFMUME(path, name="vdp")
    res = _run(blk, 10.0, ["x0", "x1"])
    native = VanDerPol(mu=1.0, x0=(2.0, 0.0), name="native")
    nat = jx.simulate(native, native.create_context(), (0.0, 10.0), options=TIGHT,
                      recorded_signals={"x": native.output_ports[0]})
    x_nat = np.asarray(nat.outputs["x"])
    # The same equations and solver: the same steps, so the values agree at every recorded time.
    assert len(nat.time) == len(res.time)
    np.testing.assert_allclose(res.outputs["x0"], x_nat[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.outputs["x1"], x_nat[:, 1], rtol=0, atol=1e-9)
    ref = _fmpy(path, 10.0, ["x0", "x1"])
    np.testing.assert_allclose(res.outputs["x0"], _at(ref, "x0", res.time), rtol=0, atol=1e-5)


def test_model_exchange_errors(fmu):
    with pytest.raises(BlockInitializationError, match="provides neither co-simulation nor model exchange"):
        ModelicaFMUME(fmu("fmi3", "Clocks"), name="c")
    with pytest.raises(BlockInitializationError, match="cannot set FMU parameter 'q'"):
        ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="c", parameters={"q": 1.0})


def test_discrete_inputs_change_at_events_and_outputs_feed_through(fmu):
    """Feedthrough: each output is its input. A discrete input reaches the FMU at the event its change fires
    (event mode), a continuous one at every evaluation; both outputs follow them exactly."""
    blk = ModelicaFMUME(fmu("fmi2", "Feedthrough"), name="ft")
    b = jx.DiagramBuilder()
    b.add(blk)
    ports = {p.name: p for p in blk.input_ports}
    sources = {"Float64_continuous_input": Ramp(slope=2.0, start_time=0.0, name="ramp"),
               "Float64_discrete_input": Step(0.0, 2.5, 0.5, name="step"),
               "Int32_input": Step(0, 3, 0.25, name="istep")}
    for name, src in sources.items():
        b.add(src)
        b.connect(src.output_ports[0], ports[name])
    ports["Boolean_input"].fix_value(np.bool_(True))
    ports["Enumeration_input"].fix_value(np.int32(2))
    d = b.build(name="d")
    out = {p.name: p for p in blk.output_ports}
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), options=TIGHT,
                      recorded_signals={n: out[n] for n in ("Float64_continuous_output", "Float64_discrete_output",
                                                            "Int32_output", "Boolean_output")})
    t = np.asarray(res.time)
    np.testing.assert_allclose(res.outputs["Float64_continuous_output"], 2.0 * t, rtol=0, atol=1e-12)
    disc = np.asarray(res.outputs["Float64_discrete_output"])
    # The change at 0.5 is an event: two samples there, before and after.
    at = np.nonzero(np.abs(t - 0.5) < 1e-12)[0]
    assert len(at) >= 2 and disc[at[0]] == 0.0 and disc[at[-1]] == 2.5
    np.testing.assert_array_equal(disc[t < 0.5 - 1e-12], 0.0)
    np.testing.assert_array_equal(disc[t > 0.5 + 1e-12], 2.5)
    ints = np.asarray(res.outputs["Int32_output"])
    np.testing.assert_array_equal(ints[t > 0.25 + 1e-12], 3)
    np.testing.assert_array_equal(ints[t < 0.25 - 1e-12], 0)
    # Discrete inputs held from the start reach the FMU in the event at the start time (the first sample at
    # t = 0 is the FMU's value from before it).
    flags = np.asarray(res.outputs["Boolean_output"])
    start = np.nonzero(t == 0.0)[0]
    assert flags[start[-1]] and np.all(flags[t > 0])


def test_a_terminate_request_ends_the_run_at_that_event(fmu):
    """Stair asks to terminate when its counter reaches 10 (at t = 9): the run ends there, as fmpy's does."""
    path = fmu("fmi2", "Stair")
    blk = ModelicaFMUME(path, name="st")
    res = _run(blk, 12.0, ["counter"])
    assert float(res.time[-1]) == pytest.approx(9.0, abs=1e-9)
    assert int(np.asarray(res.outputs["counter"])[-1]) == 10
    ref = fmpy.simulate_fmu(path, fmi_type="ModelExchange", stop_time=12.0, output=["counter"])
    # fmpy stops there too (its last row is the value from before that event; ours also records the one after).
    assert float(ref["time"][-1]) == pytest.approx(9.0, abs=1e-9) and int(ref["counter"][-1]) == 9


@pytest.mark.slow
def test_array_states_match_the_closed_form(fmu):
    """FMI 3 StateSpace: x' = A x + B u, y = C x + D u with A = B = C = D = I, x0 = 0 and u = (1, 2, 3), so
    y = exp(t) u: three continuous states in one array variable."""
    blk = ModelicaFMUME(fmu("fmi3", "StateSpace"), name="ss")
    blk.input_ports[0].fix_value(np.array([1.0, 2.0, 3.0]))
    res = _run(blk, 2.0, ["y"])
    exact = np.exp(np.asarray(res.time))[:, None] * np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(res.outputs["y"], exact, rtol=1e-6, atol=0)


class _StepEventsAsked:
    """A fake at the fmpy-call level: no Reference FMU asks for step events (their completedIntegratorStep
    always answers False, and pythonfmu3's export wrapper does too), so this wraps a Dahlquist instance's
    `completedIntegratorStep` to answer enterEventMode=True while x <= `event_below` (and terminate while
    x <= `stop_below`), and records the FMI calls that follow, with the time the block last set (the block
    sets it through the FMI function itself, so that is read from the block's `_at`)."""

    def __init__(self, blk, event_below, stop_below=-1.0):
        self.fmu = blk._host.fmu
        self.vr = blk.model_description.derivatives[0].variable.derivative.valueReference
        self.event_below, self.stop_below = event_below, stop_below
        self.asked = 0
        self.asked_at: list[float] = []  # the time set when each completedIntegratorStep came
        self.events: list[float] = []
        real = {name: getattr(self.fmu, name) for name in ("completedIntegratorStep", "enterEventMode")}
        self.t = 0.0

        def completed(noSetFMUStatePriorToCurrentPoint=True):
            self.asked += 1
            self.asked_at.append(self.t)
            x = self.fmu.getReal([self.vr])[0]
            real["completedIntegratorStep"](noSetFMUStatePriorToCurrentPoint)
            return x <= self.event_below, x <= self.stop_below

        block_at = blk._at

        def at(t, *args, **kwargs):
            self.t = float(t)
            return block_at(t, *args, **kwargs)

        def enter():
            self.events.append(self.t)
            return real["enterEventMode"]()

        self.fmu.completedIntegratorStep, self.fmu.enterEventMode = completed, enter
        blk._at = at


def _step_before(res, t_event):
    """The start of the accepted step that ended at `t_event` (every accepted step is recorded)."""
    times = np.unique(np.asarray(res.time))
    assert t_event in times  # the event is at a step's end, exactly
    return times[times < t_event][-1]


def test_step_events_are_honoured_when_the_fmu_asks(fmu):
    """An FMU whose completedIntegratorStep asks for event mode once x falls to 0.5 (a fake, see
    `_StepEventsAsked`): as FMI prescribes, it is asked once per accepted step, and the event is at the end of
    the first accepted step that ends with x <= 0.5 (no location), where the event iteration runs once; the
    trajectory stays the closed form. A terminate request ends the run at such a step's end."""
    k = 0.7
    blk = ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="dq", parameters={"k": k})
    assert blk.static_parameters["step_events"]  # FMI 2 Dahlquist does not declare completedIntegratorStepNotNeeded
    fake = _StepEventsAsked(blk, event_below=0.5)
    res = _run(blk, 2.0, ["x"])
    np.testing.assert_allclose(res.outputs["x"], np.exp(-k * res.time), rtol=0, atol=1e-6)
    # Event mode at one instant only (the reset map may be evaluated more than once there: each evaluation
    # restores the FMU to the state before the event, so the result is the same).
    assert len(set(fake.events)) == 1 and int(res.context.discrete_state["n"]) == 1
    t_event = fake.events[0]
    assert np.exp(-k * _step_before(res, t_event)) > 0.5 >= np.exp(-k * t_event)
    assert t_event > np.log(2.0) / k + 1e-6  # at the step's end, not where x = 0.5
    assert len(np.nonzero(res.time == t_event)[0]) == 2  # recorded before and after the event
    # Asked once at the end of every accepted step, and nowhere inside one: the other calls are at the start
    # and at the event (the guards there and after its resets, within a host call's difference quotient).
    ends = np.unique(np.asarray(res.time))[1:]
    assert len(ends) == res.stats.accepted_steps
    asked = np.asarray(fake.asked_at)
    for t in ends[ends != t_event]:
        assert np.sum(asked == t) == 1
    elsewhere = asked[~np.isin(asked, ends)]
    assert np.all((np.abs(elsewhere) < 1e-6) | (np.abs(elsewhere - t_event) < 1e-6))

    stop = ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="dq2", parameters={"k": k})
    fake = _StepEventsAsked(stop, event_below=0.5, stop_below=0.25)
    res = _run(stop, 5.0, ["x"])
    t_stop = float(res.time[-1])
    assert np.exp(-k * _step_before(res, t_stop)) > 0.25 >= np.exp(-k * t_stop)
    assert len(set(fake.events)) == 2 and int(res.context.discrete_state["n"]) == 2


def test_step_events_beside_state_events(fmu):
    """BouncingBall (one event indicator: at a step's end the step-event answer comes in the indicators' host
    call) with the fake asking for event mode once h falls to 0.5 (the ball never climbs back above 0.5): every
    bounce at its closed-form time, located by our search, and the step event at the end of the first accepted
    step that ends with h <= 0.5."""
    blk = ModelicaFMUME(fmu("fmi2", "BouncingBall"), name="bb")
    fake = _StepEventsAsked(blk, event_below=0.5)
    # Steps of at most 0.05 s: free fall is a quadratic, which Dopri5 would cross in one step from h = 1 to
    # the ground, and the step event would come with the first bounce.
    res = _run(blk, 2.0, ["h", "v"], options=TIGHT.replace(max_minor_step_size=0.05))
    g, e = 9.81, 0.7
    t1 = np.sqrt(2 / g)
    bounces = t1 + np.concatenate([[0.0], np.cumsum(2 * e ** np.arange(1, 8) * t1)])
    bounces = bounces[bounces < 2.0]
    v = np.asarray(res.outputs["v"])
    np.testing.assert_allclose(res.time[np.nonzero(np.diff(v) > 0.1)[0]], bounces, rtol=0, atol=1e-9)
    events = np.array(sorted(set(fake.events)))
    assert len(events) == len(bounces) + 1
    np.testing.assert_allclose(events[1:], bounces, rtol=0, atol=1e-9)
    t_step = events[0]
    height = lambda t: 1.0 - g * t**2 / 2  # noqa: E731 (the first fall)
    assert height(_step_before(res, t_step)) > 0.5 >= height(t_step) and t_step < bounces[0]
    assert res.stats.event_counts["bb.step_event"] == 1
    assert int(res.context.discrete_state["n"]) == len(events)


def test_step_events_follow_the_model_description(fmu):
    """FMI 3 Reference FMUs say needsCompletedIntegratorStep="false": no step-event guard, no call; FMI 2 ones
    need it (no completedIntegratorStepNotNeeded) and answer False, so no event; `step_events=False` opts out."""
    three = ModelicaFMUME(fmu("fmi3", "Dahlquist"), name="d3")
    assert not three.static_parameters["step_events"]
    assert "step_event" not in [z.name for z in three._zero_crossings]
    assert "step_event" in [z.name for z in ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="d")._zero_crossings]
    off = ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="d2", step_events=False)
    fake = _StepEventsAsked(off, event_below=0.5)
    _run(off, 2.0, ["x"])
    assert fake.asked == 0 and fake.events == []


def test_parameters_change_between_runs(fmu):
    """FMU parameters are context parameters: a new value re-initialises the FMU at the next run. Dahlquist's k
    (fixed: set before initialisation) against fmpy given the same start value and the closed form; the
    construction value again afterwards."""
    path = fmu("fmi2", "Dahlquist")
    blk = ModelicaFMUME(path, name="dq")
    assert float(blk.dynamic_parameters["k"]) == 1.0
    ctx = blk.create_context()
    opts = TIGHT
    for k in (0.3, 1.0):
        res = jx.simulate(blk, ctx.with_parameter("k", k), (0.0, 4.0), options=opts,
                          recorded_signals={"x": blk.output_ports[0]})
        np.testing.assert_allclose(res.outputs["x"], np.exp(-k * res.time), rtol=0, atol=1e-6)
        ref = fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                                stop_time=4.0, output_interval=0.002, output=["x"], start_values={"k": k})
        np.testing.assert_allclose(res.outputs["x"], _at(ref, "x", res.time), rtol=0, atol=1e-6)


@pytest.mark.slow
def test_a_tunable_parameter_changes_the_bounces(fmu):
    """BouncingBall's e (tunable) changed in the context: the bounce times of e = 0.5, against the closed form
    and fmpy given the same start value."""
    opts = TIGHT
    path = fmu("fmi2", "BouncingBall")
    ball = ModelicaFMUME(path, name="bb")
    e = 0.5
    res = jx.simulate(ball, ball.create_context().with_parameter("e", e), (0.0, 2.0), options=opts,
                      recorded_signals={"v": {p.name: p for p in ball.output_ports}["v"]})
    v = np.asarray(res.outputs["v"])
    jumps = res.time[np.nonzero(np.diff(v) > 0.1)[0]]
    g, h0 = 9.81, 1.0
    t1 = np.sqrt(2 * h0 / g)
    expected = t1 + np.concatenate([[0.0], np.cumsum(2 * e ** np.arange(1, 6) * t1)])
    expected = expected[expected < 2.0]
    assert len(jumps) == len(expected) >= 3
    np.testing.assert_allclose(jumps, expected, rtol=0, atol=1e-9)
    ref = fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10, stop_time=2.0,
                            output_interval=0.001, output=["v"], start_values={"e": e})
    ref_jumps = ref["time"][np.nonzero(np.diff(ref["v"]) > 0.1)[0]]
    np.testing.assert_allclose(jumps, ref_jumps[:len(jumps)], atol=1e-6)


def test_a_parameter_that_moves_the_initial_state_is_refused(fmu):
    """No Reference FMU derives its initial states from a parameter (StateSpace's x0 is not used), so a fake at
    the fmpy-call level makes Dahlquist's `getContinuousStates` answer x = k. The context fixed x0 = 1 at
    construction: k = 0.5 in the context is refused, saying what to do; k = 1 still runs afterwards."""
    import ctypes

    from jaxonomy.framework.errors import SimulationError

    blk = ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="dq")
    model = blk._host.fmu
    vr_k = next(v.valueReference for v in blk.model_description.modelVariables if v.name == "k")

    def states_from_k(x, nx):
        ctypes.cast(x, ctypes.POINTER(ctypes.c_double))[0] = model.getReal([vr_k])[0]

    model.getContinuousStates = states_from_k
    ctx = blk.create_context()
    # Raised by the block inside the run; `simulate` hands it on as a SimulationError with the block's message.
    with pytest.raises(SimulationError, match="'dq': changing parameters \\['k'\\] changes its initial continuous "
                                                "states \\(\\[1.0\\] -> \\[0.5\\]\\).*construct the block with "
                                                "parameters=\\{...\\} set to the new values instead"):
        jx.simulate(blk, ctx.with_parameter("k", 0.5), (0.0, 0.1))
    res = jx.simulate(blk, ctx, (0.0, 1.0), options=TIGHT, recorded_signals={"x": blk.output_ports[0]})
    np.testing.assert_allclose(res.outputs["x"], np.exp(-np.asarray(res.time)), rtol=0, atol=1e-6)


def test_a_run_after_a_failed_fmi_call_starts_afresh(fmu):
    """A failed FMI call frees the instance (its message carries the call); the next run initialises the FMU
    again and matches the closed form. A fake FMI function makes one fmi2GetDerivatives call answer fmi2Error."""
    from jaxonomy.framework.errors import SimulationError

    blk = ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="dq")
    functions = blk._host.fmu._functions
    real = functions["fmi2GetDerivatives"]
    failures = [1]

    def flaky(*args):
        if failures:
            failures.pop()
            return 3  # fmi2Error
        return real(*args)

    functions["fmi2GetDerivatives"] = flaky
    with pytest.raises(SimulationError, match="'dq': FMI call fmi2GetDerivatives failed with status ERROR"):
        jx.simulate(blk, blk.create_context(), (0.0, 1.0))
    assert not blk._host.live
    res = jx.simulate(blk, blk.create_context(), (0.0, 1.0), options=TIGHT, recorded_signals={"x": blk.output_ports[0]})
    np.testing.assert_allclose(res.outputs["x"], np.exp(-np.asarray(res.time)), rtol=0, atol=1e-6)
    blk.close()
    with pytest.raises(SimulationError, match="'dq': the block's FMU was released \\(close\\(\\)\\); make a new block"):
        jx.simulate(blk, blk.create_context(), (0.0, 1.0))
