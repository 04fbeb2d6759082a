"""Jaxonomy 3.1 compatibility: Diagram, Context, ports and LeafSystem members
(API-GAPS.md section 4)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy import library as lib
from jaxonomy.framework.errors import AlgebraicLoopError, BuildError, ParameterError
from jaxonomy.framework.ports import DependencyTicket


class TwoIn(jx.LeafSystem):
    """y = u0 (feedthrough from input 0 only, declared with the port's ticket); u1 is not read."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.declare_input_port()
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u0, u1: u0, prerequisites_of_calc=[self.input_ports[0].ticket])


class Decay(jx.LeafSystem):
    def __init__(self, x0, mass_matrix=None, **kw):
        super().__init__(**kw)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x0, float), ode=lambda t, s, u: -s.continuous_state + u,
                                      mass_matrix=mass_matrix)
        self.declare_continuous_state_output()


def _loop_through_input_1():
    """TwoIn's output feeds its own input 1: a loop only if input 1 were feedthrough."""
    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(3.0, name="c"))
    two = b.add(TwoIn(name="two"))
    b.connect(c.output_ports[0], two.input_ports[0])
    b.connect(two.output_ports[0], two.input_ports[1])
    return b.build(), c, two


def test_port_ticket_declares_feedthrough_from_one_input():
    d, c, two = _loop_through_input_1()
    assert two.get_feedthrough() == [(0, 0)]
    assert two.input_ports[0].ticket != two.input_ports[1].ticket
    assert two.input_ports[0].ticket not in set(DependencyTicket)
    ctx = d.create_context()  # no algebraic loop
    assert float(two.output_ports[0].eval(ctx)) == 3.0


def test_all_inputs_ticket_still_makes_a_loop():
    class AllIn(TwoIn):
        def __init__(self, **kw):
            jx.LeafSystem.__init__(self, **kw)
            self.declare_input_port()
            self.declare_input_port()
            self.declare_output_port(lambda t, s, u0, u1: u0, prerequisites_of_calc=[DependencyTicket.u])

    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(3.0, name="c"))
    a = b.add(AllIn(name="a"))
    b.connect(c.output_ports[0], a.input_ports[0])
    b.connect(a.output_ports[0], a.input_ports[1])
    with pytest.raises(AlgebraicLoopError):
        b.build().create_context()


def _chain():
    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(2.0, name="c"))
    g = b.add(lib.Gain(3.0, name="g"))
    x = b.add(Decay([1.0, 2.0], name="x"))
    y = b.add(Decay(0.5, mass_matrix=[2.0], name="y"))
    b.connect(c.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], x.input_ports[0])
    b.connect(g.output_ports[0], y.input_ports[0])
    return b.build(name="chain"), c, g, x, y


def test_input_port_eval_and_eval_input():
    d, c, g, x, y = _chain()
    ctx = d.create_context()
    assert float(g.input_ports[0].eval(ctx)) == 2.0
    assert float(x.input_ports[0].eval(ctx)) == 6.0
    assert float(x.eval_input(ctx)) == 6.0 and float(g.eval_input(ctx, port_index=0)) == 2.0
    locator = (g, 0)
    assert float(jax.jit(lambda cx: d.eval_subsystem_output_port(cx, locator))(ctx)) == 6.0
    assert float(jax.jit(lambda cx: d.eval_subsystem_input_port(cx, locator))(ctx)) == 2.0


def test_input_port_eval_of_an_exported_input():
    b = jx.DiagramBuilder()
    g = b.add(lib.Gain(3.0, name="g"))
    b.export_input(g.input_ports[0], "u")
    b.export_output(g.output_ports[0], "y")
    inner = b.build(name="inner")
    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(5.0, name="c"))
    b.add(inner)
    b.connect(c.output_ports[0], inner.input_ports[0])
    d = b.build()
    ctx = d.create_context()
    assert float(inner.input_ports[0].eval(ctx)) == 5.0
    assert float(inner.output_ports[0].eval(ctx)) == 15.0


def test_counts_and_mass_matrices():
    d, c, g, x, y = _chain()
    ctx = d.create_context()
    assert d.num_systems == 4
    assert ctx.num_continuous_states == 3
    assert ctx[x.system_id].num_continuous_states == 2 and ctx[c.system_id].num_continuous_states == 0
    assert d.has_mass_matrix and not x.has_mass_matrix and y.has_mass_matrix
    np.testing.assert_array_equal(x.mass_matrix, np.eye(2))
    np.testing.assert_array_equal(y.mass_matrix, [[2.0]])
    assert c.mass_matrix is None
    identity = Decay([0.0, 0.0], mass_matrix=np.eye(2))
    assert not identity.has_mass_matrix
    np.testing.assert_array_equal(identity.mass_matrix, np.eye(2))
    np.testing.assert_array_equal(Decay([0.0, 0.0], mass_matrix=[1.0, 3.0]).mass_matrix, np.diag([1.0, 3.0]))
    with pytest.raises(BuildError, match=r"mass_matrix has shape \(3,\), expected \(2, 2\)"):
        Decay([0.0, 0.0], mass_matrix=[1.0, 2.0, 3.0])


def test_eval_time_derivatives_through_the_diagram():
    d, c, g, x, y = _chain()
    ctx = d.create_context()
    derivs = d.eval_time_derivatives(ctx)
    assert len(derivs) == 2
    np.testing.assert_allclose(derivs[0], 6.0 - np.array([1.0, 2.0]))
    np.testing.assert_allclose(derivs[1], 6.0 - 0.5)
    np.testing.assert_allclose(x.eval_time_derivatives(ctx), [5.0, 4.0])
    other = Decay(0.0, name="other")
    with pytest.raises(BuildError, match="Decay 'other' is not part of 'chain'"):
        other.eval_time_derivatives(ctx)


def test_pprint_takes_a_print_like_callable():
    d, *_ = _chain()
    seen = []
    text = d.pprint(seen.append)
    assert seen == [text]
    assert text.splitlines()[0] == "chain (Diagram)" and "└── y (Decay)" in text
    plain = d.pprint(output=None, fancy=False)
    assert plain.splitlines()[1] == "  c (Constant)"


def test_zero_crossing_events_collection():
    b = jx.DiagramBuilder()
    relay = b.add(lib.Relay(0.5, -0.5, 1.0, 0.0, 0.0, name="r"))
    s = b.add(lib.Sine(name="s"))
    b.connect(s.output_ports[0], relay.input_ports[0])
    d = b.build()
    events = d.zero_crossing_events
    assert len(events) == len(relay.zero_crossing_events) == len(events.events) > 0


def test_check_types_raises_the_first_error():
    class BadShape(jx.LeafSystem):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.declare_continuous_state(default_value=jnp.zeros(2), ode=lambda t, s: jnp.zeros(3),
                                          requires_inputs=False)

    b = jx.DiagramBuilder()
    b.add(BadShape(name="bad"))
    d = b.build()
    with pytest.raises(jx.JaxonomyError, match="bad"):
        d.check_types(d.create_context())
    good, *_ = _chain()
    assert good.check_types(good.create_context()) is None


def test_parameters_as_a_class_decorator():
    @jx.parameters(static=["n"], dynamic=["gain"])
    class Scaled(jx.LeafSystem):
        def __init__(self, n=2, gain=1.5, **kw):
            super().__init__(**kw)
            self.declare_output_port(lambda t, s, gain: gain * jnp.ones(n), requires_inputs=False)

    blk = Scaled(n=3, gain=2.0)
    assert Scaled.__parameters__ == {"static": ["n"], "dynamic": ["gain"]}
    assert blk.static_parameters == {"n": 3} and float(blk.dynamic_parameters["gain"]) == 2.0
    np.testing.assert_allclose(blk.output_ports[0].eval(blk.create_context()), [2.0, 2.0, 2.0])


def test_submodel_function_arity_and_output_errors():
    b = jx.DiagramBuilder()
    g = b.add(lib.Gain(3.0, name="g"))
    b.export_input(g.input_ports[0], "u")
    b.export_output(g.output_ports[0], "y")
    d = b.build(name="inner")
    ctx = d.create_context()
    f = jx.submodel_function(d)
    assert float(f(ctx, 2.0)) == 6.0
    with pytest.raises(TypeError, match=r"expected 1 input\(s\), got 2"):
        f(ctx, 1.0, 2.0)
    with pytest.raises(TypeError, match=r"expected 1 input\(s\), got 0; pass values for \['u'\]"):
        f(ctx)
    with pytest.raises(ValueError, match="has no output ports"):
        jx.submodel_function(d, output_ports=[])


def test_output_port_with_a_list_of_inputs_gets_none_for_the_others():
    class Pick(jx.LeafSystem):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.declare_input_port()
            self.declare_input_port()
            self.declare_output_port(lambda t, s, u0, u1: u1 * 2.0 if u0 is None else u0, requires_inputs=[1])

    b = jx.DiagramBuilder()
    c0, c1 = b.add(lib.Constant(1.0, name="c0"), lib.Constant(5.0, name="c1"))
    p = b.add(Pick(name="p"))
    b.connect(c0.output_ports[0], p.input_ports[0])
    b.connect(c1.output_ports[0], p.input_ports[1])
    d = b.build()
    assert float(p.output_ports[0].eval(d.create_context())) == 10.0


def test_with_parameter_checks_the_shape():
    b = jx.DiagramBuilder()
    osc = b.add(lib.Gain(2.0, name="osc"))
    c = b.add(lib.Constant(1.0, name="c"))
    b.connect(c.output_ports[0], osc.input_ports[0])
    d = b.build()
    ctx = d.create_context()
    assert float(ctx.with_parameter("osc.gain", 3.0).parameters["osc.gain"]) == 3.0
    with pytest.raises(ValueError, match=r"parameter 'gain' \(osc.gain\) has shape \(\), got a value of shape \(3,\)"):
        ctx.with_parameters({"osc.gain": jnp.ones(3)})
    leaf_ctx = ctx[osc.system_id]
    with pytest.raises(ValueError, match="osc.gain"):
        leaf_ctx.with_parameter("gain", [1.0, 2.0])
    with pytest.raises(ValueError, match=r"'gain' \(osc.gain\) has shape \(\), got a value of shape \(2,\)"):
        osc.with_parameter("gain", [1.0, 2.0])


def test_parameter_set_then_a_new_context_re_reads_block_parameters():
    from jaxonomy.framework.parameters import Parameter

    kp = Parameter(2.0, name="kp")
    b = jx.DiagramBuilder()
    e = b.add(lib.Constant(1.5, name="e"))
    pid = b.add(lib.PID(kp=kp, ki=0.0, kd=0.0, name="pid"))
    g = b.add(lib.Gain(kp * 3, name="g"))  # an expression of the Parameter
    b.connect(e.output_ports[0], pid.input_ports[0])
    b.connect(e.output_ports[0], g.input_ports[0])
    d = b.build()
    old = d.create_context()
    assert float(pid.output_ports[0].eval(old)) == 3.0 and float(g.output_ports[0].eval(old)) == 9.0
    kp.set(5.0)
    ctx = d.create_context()
    assert float(pid.output_ports[0].eval(ctx)) == 7.5 and float(g.output_ports[0].eval(ctx)) == 22.5
    assert float(g.output_ports[0].eval(old)) == 9.0  # an existing context keeps its values
    # A value set on the block or the context wins over the Parameter.
    assert float(g.output_ports[0].eval(ctx.with_parameter("g.gain", 2.0))) == 3.0
    assert float(g.with_parameter("gain", 4.0).create_context().parameters["gain"]) == 4.0
    kp.set(jnp.ones(2))
    with pytest.raises(ValueError, match="Parameter kp now gives 'kp' shape \\(2,\\)"):
        d.create_context()


# -- dynamic_parameters as Parameter objects; pytree parameters (section 4) -----------------


def test_dynamic_parameters_gives_parameter_objects():
    from jaxonomy.framework.parameters import Parameter

    g = lib.Gain(np.array([1.0, 2.0]), name="g")
    p = g.dynamic_parameters["gain"]
    assert isinstance(p, Parameter) and p.name == "gain"
    np.testing.assert_array_equal(p.get(), [1.0, 2.0])
    # ... and still the value: arithmetic, NumPy and JAX see the array (plain results, not tied).
    np.testing.assert_array_equal(np.asarray(p * 3), [3.0, 6.0])
    assert not isinstance(p * 3, Parameter) and float(jnp.sum(jnp.asarray(p))) == 3.0
    ctx = g.create_context()
    p.set([4.0, 5.0])  # for the next context; an existing context keeps its value
    np.testing.assert_array_equal(np.asarray(ctx.parameters["gain"]), [1.0, 2.0])
    np.testing.assert_array_equal(np.asarray(g.create_context().parameters["gain"]), [4.0, 5.0])
    with pytest.raises(ParameterError, match=r"g\.gain.*shape \(2,\).*shape \(3,\)"):
        p.set([1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="is a copy"):
        p[0:1].set(1.0)  # a view of it is not tied to the block


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class _Line:
    slope: jax.Array
    intercept: jax.Array


class _LineBlock(jx.LeafSystem):
    def __init__(self, line, **kw):
        super().__init__(**kw)
        self.declare_dynamic_parameter("line", line, as_array=False)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, line: line.slope * u + line.intercept)


def test_pytree_parameter_is_kept_and_replaced_under_jit():
    blk = _LineBlock(_Line(jnp.array(2.0), jnp.array(1.0)), name="line")
    assert isinstance(blk.dynamic_parameters["line"], _Line)
    b = jx.DiagramBuilder()
    clock = b.add(lib.Clock(name="t"))
    b.add(blk)
    b.connect(clock.output_ports[0], blk.input_ports[0])
    d = b.build()
    ctx = d.create_context()

    def y_end(line):
        res = jx.simulate(d, ctx.with_parameter("line.line", line), (0.0, 1.5),
                          recorded_signals={"y": blk.output_ports[0]})
        return res.outputs["y"][-1]

    # y(1.5) = slope * 1.5 + intercept, with the new pytree value (traced under jit).
    assert float(jax.jit(y_end)(_Line(jnp.array(3.0), jnp.array(-1.0)))) == pytest.approx(3.5, abs=1e-12)
    assert float(y_end(_Line(jnp.array(0.5), jnp.array(2.0)))) == pytest.approx(2.75, abs=1e-12)
    with pytest.raises(ParameterError, match=r"_LineBlock 'line': parameter 'line' is a _Line pytree"):
        ctx.with_parameter("line.line", (1.0, 2.0))


def test_sorted_callbacks_is_the_evaluation_order():
    b = jx.DiagramBuilder()
    x = b.add(lib.Integrator(1.0, name="x"))
    g = b.add(lib.Gain(-2.0, name="g"))
    s = b.add(lib.Adder(2, name="s"))
    c = b.add(lib.Constant(0.5, name="c"))
    b.connect(x.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], s.input_ports[0])
    b.connect(c.output_ports[0], s.input_ports[1])
    b.connect(s.output_ports[0], x.input_ports[0])
    d = b.build()
    order = d.sorted_callbacks
    assert sorted(order) == sorted(["x.out_0", "x.in_0", "g.in_0", "g.out_0", "s.in_0", "s.in_1", "s.out_0",
                                    "c.out_0"])
    pos = {name: k for k, name in enumerate(order)}
    # Every edge of the data flow points forward: a source before the input it feeds, an input
    # before the output that reads it. The integrator's input is read by its ODE only: last.
    for before, after in (("x.out_0", "g.in_0"), ("g.in_0", "g.out_0"), ("g.out_0", "s.in_0"),
                          ("c.out_0", "s.in_1"), ("s.in_0", "s.out_0"), ("s.in_1", "s.out_0"),
                          ("s.out_0", "x.in_0")):
        assert pos[before] < pos[after], (before, after, order)
    assert order[-1] == "x.in_0"
    assert lib.Gain(1.0, name="alone").sorted_callbacks == ["alone.in_0", "alone.out_0"]


# -- initialize / create_dependency_graph (section 4) --------------------------------------


def test_initialize_reconfigures_a_block_in_place():
    s = lib.LTISystem(-1.0, 1.0, 1.0, 0.0, name="s")
    assert s.get_feedthrough() == [] and s.is_feedthrough is False
    b = jx.DiagramBuilder()
    u = b.add(lib.Constant(1.0, name="u"))
    b.add(s)
    b.connect(u.output_ports[0], s.input_ports[0])
    d = b.build()
    sid = s.system_id
    s.initialize(A=[[-2.0]], B=[[1.0]], C=[[1.0]], D=[[0.5]])  # now with direct feedthrough
    assert s.create_dependency_graph() == ["s.in_0", "s.out_0"]
    assert s.get_feedthrough() == [(0, 0)] and s.is_feedthrough is True
    assert s.system_id == sid and s.parent is d
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"y": s.output_ports[0]})
    # x' = -2 x + 1, x(0) = 0: y = (1 - e^{-2t}) / 2 + 0.5 u.
    np.testing.assert_allclose(float(np.ravel(res.outputs["y"][-1])[0]), (1 - np.exp(-2.0)) / 2 + 0.5, rtol=1e-7)
    g = lib.Gain(2.0, name="g")
    g.input_ports[0].fix_value(4.0)
    g.initialize(**g.parameters)  # unchanged
    g.initialize(gain=-1.5)
    assert float(g.output_ports[0].eval(g.create_context())) == -6.0  # the fixed input survives
    with pytest.raises(ParameterError, match="has no parameter 'gian'"):
        g.initialize(gian=1.0)


class _WeightedSum(jx.LeafSystem):
    """A block whose constructor takes *args: y = scale * sum_i w_i u_i, one input per weight."""

    def __init__(self, scale, *weights, offset=0.0, **kw):
        super().__init__(**kw)
        for _ in weights:
            self.declare_input_port()
        self.declare_dynamic_parameter("scale", scale)
        self.declare_dynamic_parameter("weights", jnp.asarray(weights, dtype=float))
        self.declare_dynamic_parameter("offset", offset)
        self.declare_output_port(lambda t, s, *u, scale, weights, offset: scale * jnp.dot(weights, jnp.stack(u))
                                 + offset)


def test_initialize_rebuilds_a_block_whose_constructor_takes_star_args():
    blk = _WeightedSum(2.0, 1.0, -3.0, offset=0.5, name="ws")
    blk.input_ports[0].fix_value(4.0)
    blk.input_ports[1].fix_value(1.0)
    blk.initialize(scale=3.0)  # a constructor argument: rebuilt, the *args kept
    assert len(blk.input_ports) == 2 and blk.name == "ws"
    y = float(blk.output_ports[0].eval(blk.create_context()))
    assert y == 3.0 * (1.0 * 4.0 - 3.0 * 1.0) + 0.5  # fixed inputs survive the rebuild
    blk.initialize(offset=-1.0)  # a keyword-only argument after *args
    assert float(blk.output_ports[0].eval(blk.create_context())) == 3.0 * 1.0 - 1.0
    blk.initialize(**blk.parameters)  # unchanged
    assert float(blk.output_ports[0].eval(blk.create_context())) == 3.0 * 1.0 - 1.0


def test_create_dependency_graph_checks_loops():
    b = jx.DiagramBuilder()
    g1 = b.add(lib.Gain(1.0, name="g1"))
    g2 = b.add(lib.Gain(1.0, name="g2"))
    b.connect(g1.output_ports[0], g2.input_ports[0])
    b.connect(g2.output_ports[0], g1.input_ports[0])
    with pytest.raises(AlgebraicLoopError):
        b.build().create_dependency_graph()


class _Decay31(jx.LeafSystem):
    """Written as for Jaxonomy 3.1: the state is declared in initialize, from the parameters."""

    def __init__(self, rate=1.0, n=2, **kw):
        super().__init__(**kw)
        self.declare_dynamic_parameter("rate", rate)
        self.declare_static_parameter("n", n)
        self.declare_output_port(lambda t, s, **p: s.continuous_state, requires_inputs=False)
        self.calls = 0

    def initialize(self, rate, n):
        self.calls += 1
        self.declare_continuous_state(default_value=jnp.ones(n), ode=lambda t, s, rate: -rate * s.continuous_state)


def test_an_initialize_override_runs_at_create_context():
    blk = _Decay31(rate=0.5, name="decay")
    b = jx.DiagramBuilder()
    b.add(blk)
    d = b.build()
    ctx = d.create_context()
    d.create_context()
    assert blk.calls == 1  # once: the parameters did not change
    res = jx.simulate(d, ctx, (0.0, 2.0))
    np.testing.assert_allclose(np.asarray(res.context[blk.system_id].continuous_state), np.exp(-1.0) * np.ones(2),
                               rtol=1e-7)
    blk.dynamic_parameters["rate"].set(1.0)
    d.create_context()
    assert blk.calls == 2
