"""Sources against closed forms and SciPy; edges located exactly in time."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.signal

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import sources as S

T_END = 5.0


class _Integrate(jx.LeafSystem):
    """x' = u: a test-local integrator (exact for piecewise polynomials once edges are steps)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=0.0, ode=lambda t, s, u, **p: u)
        self.declare_continuous_state_output()


def _build():
    b = jx.DiagramBuilder()
    blocks = {
        "step": S.Step(start_value=1.0, end_value=3.0, step_time=1.3, name="step"),
        "ramp": S.Ramp(start_value=0.5, slope=2.0, start_time=0.7, name="ramp"),
        "pulse": S.Pulse(amplitude=2.0, pulse_width=0.3, period=1.0, phase_delay=0.25, name="pulse"),
        "saw": S.Sawtooth(amplitude=1.5, frequency=0.8, phase_delay=0.4, name="saw"),
        "sine": S.Sine(amplitude=2.0, frequency=3.0, phase=0.4, bias=0.1, name="sine"),
        "chirp": S.Chirp(f0=0.5, f1=3.0, stop_time=4.0, phi=30.0, name="chirp"),
        "chirp_rad": S.Chirp(f0=1.0, f1=4.0, stop_time=4.0, phi=0.2, units="rad/s", name="chirp_rad"),
        "clock": S.Clock(name="clock"),
        "dclock": S.DiscreteClock(dt=0.25, start_time=0.5, name="dclock"),
        "counter": S.Counter(dt=0.5, max_count=3, reset_on_max=True, name="counter"),
        "sat_counter": S.Counter(dt=0.5, initial_count=1, increment=2, max_count=6, name="sat_counter"),
        "trigger": S.Constant(1.0, name="trigger"),
    }
    for blk in blocks.values():
        b.add(blk)
    ints = {}
    for key in ("step", "ramp", "pulse", "saw"):
        ints[key] = b.add(_Integrate(name=f"int_{key}"))
        b.connect(blocks[key].output_ports[0], ints[key].input_ports[0])
    b.connect(blocks["trigger"].output_ports[0], blocks["counter"].input_ports[0])
    b.connect(blocks["trigger"].output_ports[0], blocks["sat_counter"].input_ports[0])
    diagram = b.build()
    rec = {k: v.output_ports[0] for k, v in blocks.items() if k != "trigger"}
    rec.update({f"int_{k}": v.output_ports[0] for k, v in ints.items()})
    return diagram, rec


_DIAGRAM = {}
OPTS = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module", params=[0.0, 0.45], ids=["t0=0", "t0=0.45"])
def run(request):
    """One diagram, simulated from two start times (the second reuses the compiled program)."""
    if not _DIAGRAM:
        _DIAGRAM["d"] = _build()
    diagram, rec = _DIAGRAM["d"]
    t0 = request.param
    res = jx.simulate(diagram, diagram.create_context(), (t0, T_END), recorded_signals=rec, options=OPTS)
    return diagram, rec, res, t0


def _left_right(t, y):
    """(times, left values, right values): the first and last recorded row at each distinct time."""
    times, first = np.unique(t, return_index=True)
    last = np.r_[first[1:] - 1, len(t) - 1]
    return times, y[first], y[last]


def _at(times, edge):
    hits = np.flatnonzero(np.isclose(times, edge, rtol=0, atol=1e-15))
    assert hits.size == 1, f"no recorded time at the edge {edge}: the solver did not stop there"
    return int(hits[0])


def _integral(f, t0, edges):
    """A SciPy reference integral of f over [t0, T_END], split at the edges."""
    pts = [t0] + sorted(e for e in edges if t0 < e < T_END) + [T_END]
    return sum(scipy.integrate.quad(f, a, b, epsabs=1e-13, epsrel=1e-13)[0] for a, b in zip(pts[:-1], pts[1:]))


def test_step_edge_exactly_at_step_time(run):
    _, _, res, t0 = run
    times, left, right = _left_right(res.time, res.outputs["step"])
    k = _at(times, 1.3)
    assert left[k] == 1.0 and right[k] == 3.0
    np.testing.assert_array_equal(right[:k], 1.0)
    np.testing.assert_array_equal(left[k + 1:], 3.0)
    # The integral is exact only if no solver step straddles the edge.
    expected = _integral(lambda t: 1.0 if t < 1.3 else 3.0, t0, [1.3])
    assert abs(res.outputs["int_step"][-1] - expected) < 1e-10


def test_ramp_matches_closed_form_and_stops_at_kink(run):
    _, _, res, t0 = run
    t = res.time
    ramp = lambda t: 0.5 + 2.0 * np.maximum(t - 0.7, 0.0)  # noqa: E731
    np.testing.assert_allclose(res.outputs["ramp"], ramp(t), atol=1e-14)
    _at(np.unique(t), 0.7)
    assert abs(res.outputs["int_ramp"][-1] - _integral(ramp, t0, [0.7])) < 1e-10


def test_pulse_edges_are_events(run):
    _, _, res, t0 = run
    times, left, right = _left_right(res.time, res.outputs["pulse"])
    rises = 0.25 + np.arange(5)
    falls = rises + 0.3
    for edge in rises[rises > t0]:
        k = _at(times, edge)
        assert left[k] == 0.0 and right[k] == 2.0
    for edge in falls[(falls > t0) & (falls < T_END)]:
        k = _at(times, edge)
        assert left[k] == 2.0 and right[k] == 0.0
    pulse = lambda t: 2.0 if (t >= 0.25 and (t - 0.25) % 1.0 < 0.3) else 0.0  # noqa: E731
    phase = (times - 0.25) % 1.0
    inside = (times > 0.25) & (np.abs(phase) > 1e-9) & (np.abs(phase - 0.3) > 1e-9)
    np.testing.assert_array_equal(right[inside], [pulse(t) for t in times[inside]])
    np.testing.assert_array_equal(left[inside], [pulse(t) for t in times[inside]])
    expected = _integral(pulse, t0, list(rises) + list(falls))
    assert abs(res.outputs["int_pulse"][-1] - expected) < 1e-10


def test_sawtooth_resets_are_events(run):
    _, _, res, t0 = run
    times, left, right = _left_right(res.time, res.outputs["saw"])
    period = 1.25
    resets = 0.4 + period * np.arange(4)
    for r in resets[resets > t0]:
        k = _at(times, r)
        assert abs(left[k] - 1.5) < 1e-12 and abs(right[k]) < 1e-12
    saw = lambda t: 1.5 * (((t - 0.4) / period) % 1.0)  # noqa: E731
    between = np.abs(((times - 0.4) / period) % 1.0) > 1e-9
    np.testing.assert_allclose(right[between], saw(times[between]), atol=1e-12)
    np.testing.assert_allclose(left[between], saw(times[between]), atol=1e-12)
    expected = _integral(saw, t0, list(resets))
    assert abs(res.outputs["int_saw"][-1] - expected) < 1e-10


def test_periodic_signals_match_numpy_and_scipy(run):
    _, _, res, _ = run
    t = res.time
    np.testing.assert_allclose(res.outputs["sine"], 2.0 * np.sin(3.0 * t + 0.4) + 0.1, atol=1e-13)
    ref = scipy.signal.chirp(t, f0=0.5, t1=4.0, f1=3.0, method="linear", phi=30.0)
    np.testing.assert_allclose(res.outputs["chirp"], ref, atol=1e-12)
    ref_rad = np.cos(1.0 * t + 0.5 * (4.0 - 1.0) / 4.0 * t**2 + 0.2)
    np.testing.assert_allclose(res.outputs["chirp_rad"], ref_rad, atol=1e-12)
    np.testing.assert_array_equal(res.outputs["clock"], t)


def test_discrete_clock_and_counters(run):
    _, _, res, t0 = run
    # No tick fires at the end time itself, so compare on [t0, T_END).
    keep = res.time < T_END
    t = res.time[keep]
    times, left, right = _left_right(t, res.outputs["dclock"][keep])
    ref = np.where(times < 0.5, 0.5, 0.5 + 0.25 * np.floor((times - 0.5) / 0.25 + 1e-9))
    np.testing.assert_allclose(right, ref, atol=1e-12)
    samples = 0.5 + 0.25 * np.arange(18)
    for s_k in samples[(samples > t0) & (samples < T_END)][1:]:
        k = _at(times, s_k)
        assert abs(left[k] - (s_k - 0.25)) < 1e-12 and abs(right[k] - s_k) < 1e-12
    # The counter is a discrete block: it samples at t0 + k * dt.
    times, _, right = _left_right(t, res.outputs["counter"][keep])
    ticks = np.floor((times - t0) / 0.5 + 1e-9) + 1  # samples taken so far, t0 included
    assert res.outputs["counter"].dtype == np.int32
    np.testing.assert_array_equal(right, ticks % 4)
    _, _, right = _left_right(t, res.outputs["sat_counter"][keep])
    np.testing.assert_array_equal(right, np.minimum(1 + 2 * ticks, 6))


def test_new_parameter_values_reuse_the_program(run):
    diagram, rec, res, t0 = run
    ctx = diagram.create_context()
    step_ctx = ctx[diagram["step"].system_id]
    step_ctx.parameters["end_value"] = -1.0
    cache_before = dict(diagram._plan_cache)
    res2 = jx.simulate(diagram, ctx, (t0, T_END), recorded_signals=rec, options=OPTS)
    assert set(diagram._plan_cache) == set(cache_before)  # same compiled program
    expected = (1.3 - t0) * 1.0 + (T_END - 1.3) * -1.0
    assert abs(res2.outputs["int_step"][-1] - expected) < 1e-10


def _output_fn(block):
    """y(t, params) of a bare source block, through the evaluation plan."""
    plan = get_plan(block)
    ctx = block.create_context()

    def f(t, params):
        return plan.outputs(t, (ctx.state,), (params,), (), [(0, 0)])[0]

    return f, dict(ctx.parameters)


@pytest.mark.parametrize("block, t, names", [
    (S.Sine(amplitude=1.3, frequency=2.1, phase=0.3, bias=0.2), 0.77, ["amplitude", "frequency", "phase", "bias"]),
    (S.Chirp(f0=0.5, f1=2.0, stop_time=3.0, phi=10.0), 1.9, ["f0", "f1", "stop_time", "phi"]),
    (S.Chirp(f0=0.5, f1=2.0, stop_time=3.0, phi=0.1, units="rad/s"), 1.9, ["f0", "f1", "stop_time", "phi"]),
    (S.Step(start_value=1.0, end_value=2.5, step_time=0.5), 0.9, ["start_value", "end_value"]),
    (S.Ramp(start_value=0.2, slope=1.5, start_time=0.5), 1.7, ["start_value", "slope"]),
    (S.Constant(2.0), 0.3, ["value"]),
])
def test_parameter_gradients_match_finite_differences(block, t, names):
    f, params = _output_fn(block)
    for name in names:
        def g(x, name=name):
            return f(jnp.asarray(t), {**params, name: x})

        x0 = params[name]
        grad = jax.grad(g)(x0)
        eps = 1e-6
        fd = (g(x0 + eps) - g(x0 - eps)) / (2 * eps)
        assert abs(grad - fd) < 1e-7 * max(1.0, abs(fd)), name
    # Time derivative too (a source's slope, used by event location).
    dt = jax.grad(lambda tt: f(tt, params))(jnp.asarray(t))
    fd = (f(jnp.asarray(t + 1e-6), params) - f(jnp.asarray(t - 1e-6), params)) / 2e-6
    assert abs(dt - fd) < 1e-6 * max(1.0, abs(fd))


@pytest.mark.parametrize("make, needle", [
    (lambda: S.Chirp(1.0, 2.0, 3.0, units="deg", name="c"), "Chirp 'c': units='deg'"),
    (lambda: S.Chirp(1.0, 2.0, 0.0, name="c"), "Chirp 'c': stop_time=0.0"),
    (lambda: S.Pulse(period=0.0, name="p"), "Pulse 'p': period=0.0"),
    (lambda: S.Pulse(pulse_width=1.5, name="p"), "Pulse 'p': pulse_width=1.5"),
    (lambda: S.Pulse(phase_delay=float("inf"), name="p"), "Pulse 'p': phase_delay=inf"),
    (lambda: S.Sawtooth(frequency=-1.0, name="s"), "Sawtooth 's': frequency=-1.0"),
    (lambda: S.Sawtooth(phase_delay="x", name="s"), "Sawtooth 's': phase_delay='x'"),
    (lambda: S.Step(step_time=float("nan"), name="st"), "Step 'st': step_time=nan"),
    (lambda: S.Ramp(start_time=float("nan"), name="r"), "Ramp 'r': start_time=nan"),
    (lambda: S.Clock(dtype="float99", name="k"), "Clock 'k': dtype='float99'"),
    (lambda: S.DiscreteClock(dt=0.0, name="d"), "DiscreteClock 'd': dt=0.0"),
    (lambda: S.DiscreteClock(dt=0.1, start_time=float("inf"), name="d"), "DiscreteClock 'd': start_time=inf"),
    (lambda: S.Counter(dt=0.1, max_count=-1, name="n"), "Counter 'n': max_count=-1"),
    (lambda: S.Counter(dt=0.1, reset_on_max=True, name="n"), "Counter 'n': reset_on_max=True"),
    (lambda: S.Counter(dt=0.1, increment=1.5, name="n"), "Counter 'n': increment=1.5"),
])
def test_validation_messages_name_block_and_parameter(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_pulse_edge_cases_and_negative_delay():
    # Full duty: high from the (positive) delay on; zero duty: always low; negative delay wraps.
    for block, t, expected in [
        (S.Pulse(pulse_width=1.0, phase_delay=0.0), 0.3, 1.0),
        (S.Pulse(pulse_width=0.0), 0.3, 0.0),
        (S.Pulse(pulse_width=0.5, period=1.0, phase_delay=-0.25), 0.0, 1.0),
        (S.Pulse(pulse_width=0.5, period=1.0, phase_delay=-0.75), 0.0, 0.0),
    ]:
        f, params = _output_fn(block)
        assert float(f(jnp.asarray(t), params)) == expected
    res = jx.simulate(p := S.Pulse(pulse_width=0.5, period=1.0, phase_delay=-0.25), p.create_context(),
                      (0.0, 2.0), recorded_signals={"y": p.output_ports[0]})
    times, left, right = _left_right(res.time, res.outputs["y"])
    for edge, before, after in [(0.25, 1.0, 0.0), (0.75, 0.0, 1.0), (1.25, 1.0, 0.0), (1.75, 0.0, 1.0)]:
        k = int(np.flatnonzero(np.isclose(times, edge, atol=1e-12))[0])
        assert (left[k], right[k]) == (before, after)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("sources")
    assert set(S.__all__) <= set(blocks)
    for name in S.__all__:
        info = blocks[name]
        block = info.cls(**info.example_args)
        assert len(block.output_ports) == len(info.outputs)
        assert len(block.input_ports) == len(info.inputs)
        eval(info.example, vars(S))  # the documented example runs


@pytest.mark.parametrize("block, closed_form, times", [
    (S.Step(start_value=2.0, end_value=-1.0, step_time=0.7), lambda t: 2.0 if t < 0.7 else -1.0,
     [0.0, 0.69, 0.7, 0.71, 3.0]),
    (S.Pulse(amplitude=2.0, pulse_width=0.25, period=2.0, phase_delay=0.3),
     lambda t: 2.0 if t >= 0.3 and (t - 0.3 + 1e-12) % 2.0 < 0.5 else 0.0, [0.0, 0.3, 0.5, 0.8, 1.0, 2.3, 2.8]),
    (S.Sawtooth(amplitude=2.0, frequency=0.5, phase_delay=0.5), lambda t: 2.0 * ((t - 0.5 + 1e-12) % 2.0) / 2.0,
     [0.0, 0.5, 1.0, 2.5, 4.0]),
    (S.DiscreteClock(dt=0.25, start_time=0.5), lambda t: 0.5 + 0.25 * max(np.floor((t - 0.5 + 1e-12) / 0.25), 0.0),
     [0.0, 0.5, 0.6, 0.75, 1.0, 1.3]),
    (S.Ramp(start_value=1.0, slope=2.0, start_time=0.5), lambda t: 1.0 + 2.0 * max(t - 0.5, 0.0), [0.0, 0.5, 1.0]),
])
def test_a_source_evaluated_at_a_contexts_time_gives_its_value_at_that_time(block, closed_form, times):
    ctx = block.create_context()
    for t in times:
        assert float(block.output_ports[0].eval(ctx.with_time(t))) == pytest.approx(closed_form(t), abs=1e-9), t
    # Inside a run started at each of those times, the first recorded value is the same.
    for t in times[1:3]:
        res = jx.simulate(block, ctx.with_time(t), (t, t + 0.01), recorded_signals={"y": block.output_ports[0]})
        assert float(res.outputs["y"][-1 if np.isclose(closed_form(t), closed_form(t + 0.005)) else 0]) \
            == pytest.approx(closed_form(t), abs=1e-9)
