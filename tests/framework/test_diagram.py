"""Diagrams, nesting, contexts and parameters."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework import errors


class Gain(jx.LeafSystem):
    def __init__(self, k=2.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_static_parameter("label", "gain")
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, k: k * u, requires_inputs=True)


class Integrator(jx.LeafSystem):
    def __init__(self, x0=0.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=x0, ode=lambda t, s, u: u)
        self.declare_continuous_state_output()


class Clock(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_output_port(lambda t, s: t, requires_inputs=False)


def _inner():
    """Exported input -> gain -> integrator -> exported output."""
    b = jx.DiagramBuilder()
    g = b.add(Gain(3.0, name="g"))
    i = b.add(Integrator(name="i"))
    b.connect(g.output_ports[0], i.input_ports[0])
    b.export_input(g.input_ports[0], "u")
    b.export_output(i.output_ports[0], "y")
    return b.build(name="inner")


def _outer():
    b = jx.DiagramBuilder()
    clock = b.add(Clock(name="clock"))
    inner = b.add(_inner())
    b.connect(clock.output_ports[0], inner.input_ports[0])
    return b.build(), inner


def test_nested_diagram_simulates():
    diagram, inner = _outer()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 2.0), recorded_signals={"y": inner.output_ports[0]})
    # y = integral of 3 t = 1.5 t^2
    np.testing.assert_allclose(res.outputs["y"], 1.5 * res.time**2, atol=1e-9)


def test_two_levels_of_nesting_and_paths():
    b = jx.DiagramBuilder()
    clock = b.add(Clock(name="clock"))
    mid_b = jx.DiagramBuilder()
    inner = mid_b.add(_inner())
    mid_b.export_input(inner.input_ports[0], "u")
    mid_b.export_output(inner.output_ports[0], "y")
    mid = b.add(mid_b.build(name="mid"))
    b.connect(clock.output_ports[0], mid.input_ports[0])
    diagram = b.build()
    assert diagram.find_system_with_path("mid.inner.g").name == "g"
    assert diagram["mid"]["inner"]["i"].name == "i"
    params = diagram.list_parameters()
    assert float(params["mid.inner.g.k"]) == 3.0 and params["mid.inner.g.label"] == "gain"
    ctx = diagram.create_context().with_parameters({"mid.inner.g.k": 1.0})
    res = jx.simulate(diagram, ctx, (0.0, 2.0), recorded_signals={"y": mid.output_ports[0]})
    np.testing.assert_allclose(res.outputs["y"][-1], 2.0, atol=1e-9)
    assert float(ctx.parameters["mid.inner.g.k"]) == 1.0
    with pytest.raises(errors.StaticParameterError, match="'mid.inner.g.label' is static"):
        ctx.with_parameters({"mid.inner.g.label": "x"})
    with pytest.raises(errors.ParameterError, match="has no parameter 'q'"):
        diagram.get_parameter("mid.inner.g.q")


def test_context_api():
    diagram, inner = _outer()
    integ = inner["i"]
    ctx = diagram.create_context()
    assert ctx[diagram.system_id] is ctx
    leaf = ctx[integ.system_id]
    assert float(leaf.continuous_state) == 0.0
    ctx2 = ctx.with_subcontext(integ.system_id, leaf.with_continuous_state(5.0))
    assert float(ctx2[integ.system_id].continuous_state) == 5.0
    assert float(ctx[integ.system_id].continuous_state) == 0.0  # copies, not mutation
    assert [float(x) for x in ctx2.continuous_state] == [5.0]
    ctx3 = ctx2.with_continuous_state([jnp.asarray(1.0)])
    assert float(ctx3[integ.system_id].continuous_state) == 1.0
    with pytest.raises(TypeError, match="use port.eval"):
        ctx[integ.output_ports[0]]
    # port.eval evaluates any output at a context
    assert float(inner.output_ports[0].eval(ctx2)) == 5.0
    g = inner["g"]
    assert float(g.output_ports[0].eval(ctx2.with_time(2.0))) == 6.0
    # contexts are pytrees
    leaves = jax.tree_util.tree_leaves(ctx2)
    assert any(float(np.asarray(x).sum()) == 5.0 for x in leaves)


def test_leaf_with_parameter_copy_and_fixed_input():
    g = Gain(2.0, name="g")
    g2 = g.with_parameter("k", 5.0)
    assert float(g.get_parameter("k")) == 2.0 and float(g2.get_parameter("k")) == 5.0
    with pytest.raises(errors.StaticParameterError):
        g.with_parameter("label", "x")
    with g.input_ports[0].fixed(4.0):
        assert float(g.output_ports[0].eval(g.create_context())) == 8.0


def test_default_names_are_unique_per_builder_and_deterministic():
    b = jx.DiagramBuilder()
    a1, a2 = b.add(Clock(), Clock())
    assert (a1.name, a2.name) == ("Clock_0", "Clock_1")
    b2 = jx.DiagramBuilder()
    assert b2.add(Clock()).name == "Clock_0"


def test_parameter_expressions_resolve():
    k = jx.Parameter(2.0, name="k")
    g = Gain(k * 3)
    assert float(g.get_parameter("k")) == 6.0


def test_parameters_decorator_declares_arguments():
    class Scaled(jx.LeafSystem):
        @jx.parameters(static=["n"], dynamic=["gain"])
        def __init__(self, n=2, gain=1.5, **kwargs):
            super().__init__(**kwargs)
            self.declare_output_port(lambda t, s, gain: gain * jnp.ones(n), requires_inputs=False)

    blk = Scaled(n=3)
    assert blk.static_parameters == {"n": 3}
    assert float(blk.dynamic_parameters["gain"]) == 1.5
    np.testing.assert_allclose(blk.output_ports[0].eval(blk.create_context()), [1.5, 1.5, 1.5])


def test_submodel_function_is_pure_and_differentiable():
    inner = _inner()
    ctx = inner.create_context()
    ctx = ctx.with_subcontext(inner["i"].system_id, ctx[inner["i"].system_id].with_continuous_state(2.0))
    f = jx.submodel_function(inner)
    assert float(f(ctx, 1.0)) == 2.0  # y is the integrator state
    g = jx.submodel_function(inner, output_ports=[inner["g"].output_ports[0]])
    assert float(jax.jit(g)(ctx, 1.5)) == 4.5
    assert float(jax.grad(lambda u: g(ctx, u))(1.0)) == 3.0
    np.testing.assert_allclose(jax.vmap(lambda u: g(ctx, u))(jnp.arange(3.0)), [0.0, 3.0, 6.0])


def test_diagram_context_parameters_write_through():
    diagram, inner = _outer()
    ctx = diagram.create_context()
    assert float(ctx.parameters["inner.g.k"]) == 3.0
    ctx.parameters["inner.g.k"] = 0.5
    assert float(ctx[inner["g"].system_id].parameters["k"]) == 0.5
    assert dict(ctx.parameters).keys() == {"inner.g.k"}
    res = jx.simulate(diagram, ctx, (0.0, 2.0))
    np.testing.assert_allclose(res.context[inner["i"].system_id].continuous_state, 0.25 * 4, atol=1e-9)
    with pytest.raises(errors.ParameterError, match="has no parameter 'zz'"):
        ctx.parameters["inner.g.zz"] = 1.0


def test_context_time_and_scalar_parameter_values_are_read_only():
    """A context's time is a host scalar (cheap to make) and a number written with
    `with_parameter(s)` for a parameter declared as a Python number a weakly typed
    JAX scalar (`parameter_dtypes`); neither can be changed in place, so contexts
    stay immutable, and the old context keeps its value."""
    decay = jx.Decay(k=2.0, x0=1.0)
    ctx = decay.create_context(time=0.25)
    new = ctx.with_parameter("k", 3.0).with_time(0.5)
    assert float(ctx.time) == 0.25 and float(new.time) == 0.5
    assert float(ctx.parameters["k"]) == 2.0 and float(new.parameters["k"]) == 3.0
    assert new.parameters["k"].dtype == ctx.parameters["k"].dtype
    for value in (ctx.time, new.time):
        with pytest.raises(ValueError, match="read-only"):
            value[...] = 9.0
    with pytest.raises(TypeError, match="immutable"):
        new.parameters["k"][...] = 9.0
    assert float(new.parameters["k"]) == 3.0
