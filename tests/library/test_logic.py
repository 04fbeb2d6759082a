"""Logic blocks: switching times against analytic crossings of a sine, truth tables, gradients."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.context import LeafContext
from jaxonomy.framework.plan import get_plan, resolve_deferred_defaults
from jaxonomy.library import logic as L
from jaxonomy.library.sources import Constant, Pulse, Sine

W = 2.0  # sine frequency (rad/s)
T_END = 2 * np.pi  # two full periods of sin(2t)
TOL_T = 1e-9  # event location (40 bisections of steps <= 0.2 s give ~2e-13)


class _Integrate(jx.LeafSystem):
    """x' = u (as float): exact integrals of piecewise-smooth inputs once switches are events."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=0.0, ode=lambda t, s, u, **p: jnp.asarray(u, jnp.float64))
        self.declare_continuous_state_output()


def _crossings(level, direction, t_end=T_END):
    """Times where sin(W t) crosses level upward (+1) or downward (-1) in (0, t_end)."""
    a = np.arcsin(level)
    base = a if direction > 0 else np.pi - a
    ts = (base + 2 * np.pi * np.arange(-2, 4)) / W
    return np.sort(ts[(ts > 0) & (ts < t_end)])


def _switch_times(t, y):
    """Times of the first row holding a new value."""
    y = np.asarray(y)
    changed = np.flatnonzero(np.any(np.reshape(y[1:] != y[:-1], (len(y) - 1, -1)), axis=1)) + 1
    return t[changed], y[changed]


def _build():
    b = jx.DiagramBuilder()
    sine = b.add(Sine(amplitude=1.0, frequency=W, name="sine"))
    biased = b.add(Sine(amplitude=1.0, frequency=W, bias=0.8, name="biased"))
    level = b.add(Constant(0.3, name="level"))
    plus, minus = b.add(Constant(1.0, name="plus")), b.add(Constant(-1.0, name="minus"))
    blocks = {
        "cmp": L.Comparator(operator=">", name="cmp"),
        "cmp_le": L.Comparator(operator="<=", name="cmp_le"),
        "relay": L.Relay(0.5, -0.5, 2.0, -1.0, 0.0, name="relay"),
        "relay_high": L.Relay(0.5, -0.5, 2.0, -1.0, 0.0, name="relay_high"),
        "switch": L.Switch(threshold=0.3, criteria=">=", name="switch"),
        "soft": L.Switch(threshold=0.3, criteria="<", mode="soft", sharpness=5.0, name="soft"),
        "ite": L.IfThenElse(name="ite"),
        "mps": L.MultiPortSwitch(3, name="mps"),
        "sel": Sine(amplitude=1.2, frequency=W, bias=1.0, name="sel"),
    }
    for blk in blocks.values():
        b.add(blk)
    consts = [b.add(Constant(float(v), name=f"c{v}")) for v in (10, 20, 30)]
    for key in ("cmp", "cmp_le"):
        b.connect(sine.output_ports[0], blocks[key].input_ports[0])
        b.connect(level.output_ports[0], blocks[key].input_ports[1])
    b.connect(sine.output_ports[0], blocks["relay"].input_ports[0])
    b.connect(biased.output_ports[0], blocks["relay_high"].input_ports[0])
    for key in ("switch", "soft"):
        b.connect(plus.output_ports[0], blocks[key].input_ports[0])
        b.connect(sine.output_ports[0], blocks[key].input_ports[1])
        b.connect(minus.output_ports[0], blocks[key].input_ports[2])
    b.connect(blocks["cmp"].output_ports[0], blocks["ite"].input_ports[0])
    b.connect(sine.output_ports[0], blocks["ite"].input_ports[1])
    b.connect(minus.output_ports[0], blocks["ite"].input_ports[2])
    b.connect(blocks["sel"].output_ports[0], blocks["mps"].input_ports[0])
    for k, c in enumerate(consts):
        b.connect(c.output_ports[0], blocks["mps"].input_ports[k + 1])
    ints = {}
    for key in ("cmp", "relay", "switch", "ite"):
        ints[key] = b.add(_Integrate(name=f"int_{key}"))
        b.connect(blocks[key].output_ports[0], ints[key].input_ports[0])
    rec = {k: v.output_ports[0] for k, v in blocks.items()}
    rec.update({f"int_{k}": v.output_ports[0] for k, v in ints.items()})
    return b.build(), rec


@pytest.fixture(scope="module")
def run():
    diagram, rec = _build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END), recorded_signals=rec,
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12, max_minor_step_size=0.2))
    return diagram, rec, res


def test_comparator_switches_at_the_analytic_crossings_both_ways(run):
    _, _, res = run
    times, values = _switch_times(res.time, res.outputs["cmp"])
    up, down = _crossings(0.3, +1), _crossings(0.3, -1)
    np.testing.assert_allclose(times[values], up, atol=TOL_T)
    np.testing.assert_allclose(times[~values], down, atol=TOL_T)
    times, values = _switch_times(res.time, res.outputs["cmp_le"])
    np.testing.assert_allclose(times[values], down, atol=TOL_T)
    np.testing.assert_allclose(times[~values], up, atol=TOL_T)
    # Time spent above the level, integrated by the solver: right only if it stopped at every switch.
    above = sum(d - u for u, d in zip(up, down))
    assert abs(res.outputs["int_cmp"][-1] - above) < 1e-9
    # Outputs are latched between events, so no step straddles a switch (it would be rejected).
    assert res.stats.rejected_steps <= 2, res.stats
    # IfThenElse driven by the comparator: sin while above the level, -1 otherwise.
    times, _ = _switch_times(res.time, res.outputs["ite"] > 0.0)
    np.testing.assert_allclose(np.sort(times), np.sort(np.r_[up, down]), atol=TOL_T)
    expected = sum((np.cos(W * u) - np.cos(W * d)) / W for u, d in zip(up, down)) - (T_END - above)
    assert abs(res.outputs["int_ite"][-1] - expected) < 1e-9


def test_relay_switches_both_ways_with_hysteresis(run):
    _, _, res = run
    times, values = _switch_times(res.time, res.outputs["relay"])
    on, off = _crossings(0.5, +1), _crossings(-0.5, -1)
    np.testing.assert_allclose(times[values == 2.0], on, atol=TOL_T)
    np.testing.assert_allclose(times[values == -1.0], off, atol=TOL_T)
    assert res.outputs["relay"][0] == 0.0  # initial_state until the first threshold crossing
    # Integral: 0 until the first switch-on, then 2 on / -1 off.
    edges = np.r_[on[0], np.sort(np.r_[on[1:], off]), T_END]
    levels = [2.0 if k % 2 == 0 else -1.0 for k in range(len(edges) - 1)]
    expected = sum(v * (b - a) for v, a, b in zip(levels, edges[:-1], edges[1:]))
    assert abs(res.outputs["int_relay"][-1] - expected) < 1e-9
    # Starting above on_threshold: on at once, stays on (the input never falls to -0.5).
    np.testing.assert_array_equal(res.outputs["relay_high"], 2.0)


def test_switch_hard_and_soft(run):
    _, _, res = run
    times, values = _switch_times(res.time, res.outputs["switch"])
    np.testing.assert_allclose(times[values == 1.0], _crossings(0.3, +1), atol=TOL_T)
    np.testing.assert_allclose(times[values == -1.0], _crossings(0.3, -1), atol=TOL_T)
    above = sum(d - u for u, d in zip(_crossings(0.3, +1), _crossings(0.3, -1)))
    assert abs(res.outputs["int_switch"][-1] - (above - (T_END - above))) < 1e-9
    w = 1.0 / (1.0 + np.exp(-5.0 * (0.3 - np.sin(W * res.time))))  # criteria '<'
    np.testing.assert_allclose(res.outputs["soft"], w - (1 - w), atol=1e-13)


def test_multiport_switch_follows_rounded_selector(run):
    _, _, res = run
    sel = 1.2 * np.sin(W * res.time) + 1.0
    idx = np.clip(np.round(sel), 0, 2)
    ok = np.abs(sel - np.round(sel) - 0.5 * np.sign(sel - np.round(sel))) > 1e-6  # away from .5 boundaries
    np.testing.assert_array_equal(res.outputs["mps"][ok], 10.0 * (idx[ok] + 1))
    times, _ = _switch_times(res.time, res.outputs["mps"])
    # The index changes where sel crosses 0.5 or 1.5.
    ref = []
    for lv in (-0.5 / 1.2, 0.5 / 1.2):
        ref += list(_crossings(lv, +1)) + list(_crossings(lv, -1))
    np.testing.assert_allclose(np.sort(times), np.sort(ref), atol=TOL_T)


def test_latches_follow_inputs_that_jump_at_ticks_and_at_other_events():
    """A comparator fed by a Step (a jump at a periodic tick) and one fed by a Relay (a jump at
    another block's event) switch at the same instant as their input."""
    from jaxonomy.library.sources import Step

    b = jx.DiagramBuilder()
    step = b.add(Step(0.0, 1.0, step_time=0.5, name="step"))
    half = b.add(Constant(0.5, name="half"))
    sine = b.add(Sine(amplitude=1.0, frequency=W, name="sine"))
    relay = b.add(L.Relay(0.5, -0.5, 1.0, 0.0, 0.0, name="relay"))
    c1 = b.add(L.Comparator(operator=">", name="c1"))
    c2 = b.add(L.Comparator(operator=">", name="c2"))
    b.connect(step.output_ports[0], c1.input_ports[0])
    b.connect(half.output_ports[0], c1.input_ports[1])
    b.connect(sine.output_ports[0], relay.input_ports[0])
    b.connect(relay.output_ports[0], c2.input_ports[0])
    b.connect(half.output_ports[0], c2.input_ports[1])
    diagram = b.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.0),
                      recorded_signals={"c1": c1.output_ports[0], "c2": c2.output_ports[0],
                                        "relay": relay.output_ports[0]})
    times, values = _switch_times(res.time, res.outputs["c1"])
    np.testing.assert_array_equal(times, [0.5])
    assert values[0]
    times, values = _switch_times(res.time, res.outputs["c2"])
    r_times, r_values = _switch_times(res.time, res.outputs["relay"])
    np.testing.assert_array_equal(times, r_times)
    np.testing.assert_array_equal(values, r_values > 0.5)


@pytest.mark.slow
def test_switching_times_are_differentiable_through_simulate():
    """d/d(threshold) of the integral of a Relay and of a Comparator output, through event times,
    against the analytic derivative: a switch at t* with sin(W t*) = c moves by 1 / (W cos(W t*))."""
    b = jx.DiagramBuilder()
    sine = b.add(Sine(amplitude=1.0, frequency=W, name="sine"))
    relay = b.add(L.Relay(0.5, -0.5, 2.0, -1.0, 0.0, name="relay"))
    level = b.add(Constant(0.3, name="level"))
    cmp = b.add(L.Comparator(operator=">", name="cmp"))
    i_relay, i_cmp = b.add(_Integrate(name="i_relay")), b.add(_Integrate(name="i_cmp"))
    b.connect(sine.output_ports[0], relay.input_ports[0])
    b.connect(relay.output_ports[0], i_relay.input_ports[0])
    b.connect(sine.output_ports[0], cmp.input_ports[0])
    b.connect(level.output_ports[0], cmp.input_ports[1])
    b.connect(cmp.output_ports[0], i_cmp.input_ports[0])
    diagram = b.build()
    opts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=100, rtol=1e-10, atol=1e-12)

    def integrals(p):
        ctx = diagram.create_context()
        ctx[relay.system_id].parameters["on_threshold"] = p[0]
        ctx[level.system_id].parameters["value"] = p[1]
        r = jx.simulate(diagram, ctx, (0.0, 3.0), options=opts)
        return jnp.stack([r.context[i_relay.system_id].continuous_state, r.context[i_cmp.system_id].continuous_state])

    jac = np.asarray(jax.jacrev(integrals)(jnp.array([0.5, 0.3])))
    # Relay: 0 until it switches on at t1 (sin(2 t1) = 0.5), then 2: d/d(on) = -2 dt1/d(on).
    t1 = np.arcsin(0.5) / W
    # Comparator: true on (tu, td) with sin = 0.3 at both ends; both ends move inwards.
    tu = np.arcsin(0.3) / W
    expected = np.array([[-2.0 / (W * np.cos(W * t1)), 0.0], [0.0, -2.0 / (W * np.cos(W * tu))]])
    np.testing.assert_allclose(jac, expected, rtol=1e-6, atol=1e-9)


def test_edge_detection_samples_edges_of_a_pulse():
    b = jx.DiagramBuilder()
    pulse = b.add(Pulse(amplitude=1.0, pulse_width=0.5, period=1.0, phase_delay=0.1, name="pulse"))
    dets = {e: b.add(L.EdgeDetection(0.25, e, name=e)) for e in ("rising", "falling", "either")}
    primed = b.add(L.EdgeDetection(0.25, "falling", initial_state=True, name="primed"))
    for d in list(dets.values()) + [primed]:
        b.connect(pulse.output_ports[0], d.input_ports[0])
    diagram = b.build()
    rec = {k: v.output_ports[0] for k, v in dets.items()}
    rec["primed"] = primed.output_ports[0]
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.0), recorded_signals=rec)
    # Samples at 0, 0.25, ...; the pulse is high on [0.1, 0.6) + k: sampled high at 0.25 and 0.5 (+k).
    ks = np.arange(12)
    high = np.isin(ks % 4, (1, 2))
    prev = np.r_[False, high[:-1]]
    expected = {"rising": high & ~prev, "falling": prev & ~high}
    expected["either"] = expected["rising"] | expected["falling"]
    for name, want in expected.items():
        got = [res.outputs[name][np.flatnonzero(np.isclose(res.time, 0.25 * k))[-1]] for k in ks]
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert res.outputs["primed"][np.flatnonzero(res.time == 0.0)[-1]]  # True -> False at the first sample


def _context(block, *inputs):
    """A context of a bare block whose input-shaped defaults take the shapes of `inputs`."""
    ctx = LeafContext(block, jnp.asarray(0.0), block.default_state(), block.default_parameters())
    return resolve_deferred_defaults(block, ctx, external_inputs=[jnp.asarray(u) for u in inputs])


def _eval(block, *inputs, params=None):
    """Output 0 at the inputs, from the default (not yet latched) state."""
    plan = get_plan(block)
    ctx = _context(block, *inputs)
    p = dict(ctx.parameters) if params is None else params
    return plan.outputs(jnp.asarray(0.0), (ctx.state,), (p,), tuple(jnp.asarray(u) for u in inputs), [(0, 0)])[0]


def test_comparator_operators_and_tolerance():
    x = np.array([0.0, 1.0, 2.0, 2.0 + 5e-6, 2.1])
    y = np.full(5, 2.0)
    for op, ref in [(">", x > y), (">=", x >= y), ("<", x < y), ("<=", x <= y)]:
        np.testing.assert_array_equal(_eval(L.Comparator(operator=op), x, y), ref)
    close = np.abs(x - y) <= 1e-5 + 1e-8 * np.abs(y)
    np.testing.assert_array_equal(_eval(L.Comparator(operator="=="), x, y), close)
    np.testing.assert_array_equal(_eval(L.Comparator(operator="!="), x, y), ~close)


def test_boolean_blocks_against_numpy_truth_tables():
    a = np.array([0, 0, 1, 1], dtype=bool)
    b = np.array([0, 1, 0, 1], dtype=bool)
    refs = {"and": a & b, "or": a | b, "xor": a ^ b, "nand": ~(a & b), "nor": ~(a | b), "xnor": ~(a ^ b)}
    for fn, ref in refs.items():
        np.testing.assert_array_equal(_eval(L.LogicalOperator(fn.upper()), a, b.astype(float)), ref)
    m = np.array([[1, 0, 1], [1, 1, 1]], dtype=float)
    assert not _eval(L.LogicalReduce("all"), m) and _eval(L.LogicalReduce("any"), m)
    np.testing.assert_array_equal(_eval(L.LogicalReduce("all", axis=1), m), [False, True])
    np.testing.assert_array_equal(_eval(L.LogicalReduce("any", axis=0), m), [True, True, True])
    rows = [((True, True, None), 1.0), ({"inputs": (True, None, False), "output": 2.0}), ((False, None, True), 3.0)]
    tt = L.TruthTable(rows, n_inputs=3, default_output=-1.0, input_names=["p", "q", "r"])
    built = (L.TruthTableBuilder(3).add_row((True, True, None), 1.0).add_row((True, None, False), 2.0)
             .add_row((False, None, True), 3.0).default(-1.0).build())
    assert [p.name for p in tt.input_ports] == ["p", "q", "r"]
    for bits in itertools.product([False, True], repeat=3):
        p, q, r = bits
        ref = 1.0 if (p and q) else 2.0 if (p and not r) else 3.0 if (not p and r) else -1.0
        assert float(_eval(tt, *bits)) == ref
        assert float(_eval(built, *bits)) == ref


@pytest.mark.parametrize("make, inputs, wrt", [
    (lambda: L.Switch(threshold=0.2, criteria=">", mode="soft", sharpness=3.0), (1.5, 0.4, -0.7), (0, 1, 2)),
    (lambda: L.Switch(threshold=0.2, criteria="==", mode="soft", sharpness=3.0), (1.5, 0.4, -0.7), (0, 1, 2)),
    (lambda: L.Switch(threshold=0.2, criteria="!=", mode="soft", sharpness=3.0), (1.5, 0.4, -0.7), (0, 1, 2)),
    (lambda: L.Switch(threshold=0.2), (np.array([1.5, 2.0]), 0.4, -0.7), (0, 2)),
    (lambda: L.MultiPortSwitch(3), (1.2, 1.0, np.array([2.0, 3.0]), 4.0), (1, 2, 3)),
    (lambda: L.IfThenElse(), (np.array([1.0, 0.0]), np.array([2.0, 3.0]), np.array([4.0, 5.0])), (1, 2)),
    (lambda: L.Relay(0.5, -0.5, 2.0, -1.0, 0.3), (0.7,), ()),
])
def test_gradients_match_finite_differences(make, inputs, wrt):
    block = make()
    assert block.__block_info__.differentiable
    p0 = dict(block.default_parameters())
    targets = [("input", k) for k in wrt] + [("param", n) for n in p0]
    for kind, k in targets:
        def f(x, kind=kind, k=k):
            args = [jnp.asarray(u, jnp.float64) for u in inputs]
            params = dict(p0)
            if kind == "input":
                args[k] = x
            else:
                params[k] = x
            return jnp.sum(_eval(block, *args, params=params) * 1.3)

        x0 = jnp.asarray(inputs[k] if kind == "input" else p0[k], jnp.float64)
        g = np.asarray(jax.grad(f)(x0))
        fd = np.zeros(np.shape(x0))
        for idx in np.ndindex(np.shape(x0)):
            e = np.zeros(np.shape(x0))
            e[idx] = 1e-6
            fd[idx] = (f(x0 + e) - f(x0 - e)) / 2e-6
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8, err_msg=f"{kind} {k}")


@pytest.mark.parametrize("make, needle", [
    (lambda: L.Comparator(operator="=>", name="c"), "Comparator 'c': operator='=>'"),
    (lambda: L.Comparator(atol=-1.0, name="c"), "Comparator 'c': atol=-1.0"),
    (lambda: L.LogicalOperator("implies", name="lo"), "LogicalOperator 'lo': function='implies'"),
    (lambda: L.LogicalReduce("none", name="lr"), "LogicalReduce 'lr': function='none'"),
    (lambda: L.LogicalReduce("any", axis=1.5, name="lr"), "LogicalReduce 'lr': axis=1.5"),
    (lambda: L.Relay(-1.0, 1.0, 1.0, 0.0, 0.0, name="r"), "Relay 'r': off_threshold=1.0 is above on_threshold=-1.0"),
    (lambda: L.Switch(criteria="=", name="s"), "Switch 's': criteria='='"),
    (lambda: L.Switch(mode="smooth", name="s"), "Switch 's': mode='smooth'"),
    (lambda: L.Switch(sharpness=0.0, name="s"), "Switch 's': sharpness=0.0"),
    (lambda: L.MultiPortSwitch(0, name="m"), "MultiPortSwitch 'm': n_data_inputs=0"),
    (lambda: L.MultiPortSwitch(2, choice_names=["a"], name="m"), "MultiPortSwitch 'm': choice_names has 1"),
    (lambda: L.MultiPortSwitch(2, choice_names=["a", "a"], name="m"), "MultiPortSwitch 'm': choice_names=['a', 'a']"),
    (lambda: L.TruthTable([((True,), 1.0)], 2, 0.0, name="t"), "TruthTable 't': rows[0] has 1 input value(s)"),
    (lambda: L.TruthTable([((2, 1), 1.0)], 2, 0.0, name="t"), "TruthTable 't': rows[0] input value 2"),
    (lambda: L.TruthTable([(1, 2, 3)], 2, 0.0, name="t"), "TruthTable 't': rows[0]=(1, 2, 3)"),
    (lambda: L.TruthTable([{"in": 1}], 1, 0.0, name="t"), "TruthTable 't': rows[0]={'in': 1}"),
    (lambda: L.TruthTable([], 0, 0.0, name="t"), "TruthTable 't': n_inputs=0"),
    (lambda: L.TruthTable([((True,), [1.0, 2.0])], 1, 0.0, name="t"), "TruthTable 't': row outputs"),
    (lambda: L.TruthTable([], 2, 0.0, input_names=["a"], name="t"), "TruthTable 't': input_names=['a']"),
    (lambda: L.EdgeDetection(0.0, "rising", name="e"), "EdgeDetection 'e': dt=0.0"),
    (lambda: L.EdgeDetection(0.1, "up", name="e"), "EdgeDetection 'e': edge_detection='up'"),
])
def test_validation_messages_name_block_and_parameter(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("logic")
    names = [n for n in L.__all__ if hasattr(getattr(L, n), "__block_info__")]
    assert set(names) <= set(blocks)
    for name in names:
        info = blocks[name]
        info.cls(**info.example_args)
        eval(info.example, vars(L))
