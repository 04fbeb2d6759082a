"""Diagram-level parameters (`DiagramBuilder.build(parameters=...)`) and `ReferenceSubdiagram`,
against Jaxonomy 3.1's interface as API.md / API-GAPS.md state it and closed-form block outputs."""

from __future__ import annotations

import uuid

import jax
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework import Parameter
from jaxonomy.framework.errors import BuildError, ParameterError, StaticParameterError
from jaxonomy.library import Constant, Gain, ReferenceSubdiagram, ZeroOrderHold


def gain_diagram():
    """u = 1 -> Gain(k) and Gain(2 k + 1): outputs k and 2 k + 1."""
    k = Parameter(name="k", value=3.0)
    builder = jx.DiagramBuilder()
    u = builder.add(Constant(1.0, name="u"))
    g = builder.add(Gain(k, name="g"))
    h = builder.add(Gain(2 * k + 1, name="h"))
    builder.connect(u.output_ports[0], g.input_ports[0])
    builder.connect(u.output_ports[0], h.input_ports[0])
    return builder.build(parameters={"k": k}), k, g, h


def test_build_keeps_the_diagram_parameters_and_a_context_changes_every_user():
    diagram, k, g, h = gain_diagram()
    assert diagram.parameters == {"k": k}
    ctx = diagram.create_context()
    assert float(g.output_ports[0].eval(ctx)) == 3.0 and float(h.output_ports[0].eval(ctx)) == 7.0
    ctx5 = ctx.with_parameter("k", 5.0)
    assert float(g.output_ports[0].eval(ctx5)) == 5.0 and float(h.output_ports[0].eval(ctx5)) == 11.0
    assert float(ctx5.parameters["h.gain"]) == 11.0
    assert k.get() == 3.0, "a context update must not change the Parameter object (no side effect)"
    assert float(g.output_ports[0].eval(ctx)) == 3.0, "the first context is unchanged"


def test_a_diagram_parameter_is_traced_under_jit_and_grad():
    diagram, _, g, h = gain_diagram()
    ctx = diagram.create_context()

    def out(v):
        c = ctx.with_parameter("k", v)
        return g.output_ports[0].eval(c) + h.output_ports[0].eval(c)  # v + 2 v + 1

    assert float(jax.jit(out)(2.0)) == pytest.approx(7.0)
    assert float(jax.jit(out)(4.0)) == pytest.approx(13.0)
    assert float(jax.grad(out)(2.0)) == pytest.approx(3.0)


def test_diagram_with_parameters_and_simulate_follow_a_diagram_parameter():
    diagram, _, g, h = gain_diagram()
    view = diagram.with_parameters({"k": 0.5})
    res = jx.simulate(view, view.create_context(), (0.0, 1.0),
                      recorded_signals={"g": g.output_ports[0], "h": h.output_ports[0]})
    np.testing.assert_allclose(res.outputs["g"], 0.5)
    np.testing.assert_allclose(res.outputs["h"], 2.0)


def test_a_static_use_of_a_diagram_parameter_cannot_be_changed_by_a_context():
    dt = Parameter(name="dt", value=0.1)
    builder = jx.DiagramBuilder()
    u = builder.add(Constant(1.0, name="u"))
    zoh = builder.add(ZeroOrderHold(dt, name="zoh"))
    builder.connect(u.output_ports[0], zoh.input_ports[0])
    diagram = builder.build(parameters={"dt": dt})
    with pytest.raises(StaticParameterError, match="ZeroOrderHold 'zoh'.*'dt'"):
        diagram.create_context().with_parameter("dt", 0.2)


def test_bad_diagram_parameter_names_are_refused():
    builder = jx.DiagramBuilder()
    builder.add(Constant(1.0, name="u"))
    with pytest.raises(BuildError, match="without '.'"):
        builder.build(parameters={"a.b": Parameter(name="a.b", value=1.0)})


def stage(*args, instance_name, parameters, offset=0.0):
    """A registered factory: y = k u + offset (+ the sum of positional extras)."""
    builder = jx.DiagramBuilder()
    g = builder.add(Gain(parameters["k"], name="gain"))
    builder.export_input(g.input_ports[0])
    b = builder.add(Constant(offset + sum(args), name="bias"))
    from jaxonomy.library import Adder

    add = builder.add(Adder(2, name="add"))
    builder.connect(g.output_ports[0], add.input_ports[0])
    builder.connect(b.output_ports[0], add.input_ports[1])
    builder.export_output(add.output_ports[0])
    return builder.build(name=instance_name, parameters=parameters)


def two_instances(**right_kwargs):
    ref = ReferenceSubdiagram.register(stage, [Parameter(name="k", value=2.0)])
    builder = jx.DiagramBuilder()
    u = builder.add(Constant(1.0, name="u"))
    left = builder.add(ReferenceSubdiagram.create_diagram(ref, "left"))
    right = builder.add(ReferenceSubdiagram.create_diagram(ref, "right", instance_parameters={"k": 5.0},
                                                           **right_kwargs))
    builder.connect(u.output_ports[0], left.input_ports[0])
    builder.connect(u.output_ports[0], right.input_ports[0])
    return ref, builder.build(), left, right


def test_reference_subdiagram_instances_have_their_own_parameters():
    ref, top, left, right = two_instances()
    assert str(uuid.UUID(ref)) == ref  # a new UUID string
    assert left.ref_id == right.ref_id == ref and right.instance_parameters == {"k": 5.0}
    assert left.parameters["k"] is not right.parameters["k"]
    ctx = top.create_context()
    assert float(left.output_ports[0].eval(ctx)) == 2.0 and float(right.output_ports[0].eval(ctx)) == 5.0
    ctx7 = ctx.with_parameter("right.k", 7.0)
    assert float(left.output_ports[0].eval(ctx7)) == 2.0 and float(right.output_ports[0].eval(ctx7)) == 7.0


def test_reference_subdiagram_passes_extra_arguments_and_a_given_id():
    ReferenceSubdiagram.register(stage, [Parameter(name="k", value=2.0)], ref_id="stage-v1")
    d = ReferenceSubdiagram.create_diagram("stage-v1", "s", 0.25, offset=0.5)  # y = 2 u + 0.75
    builder = jx.DiagramBuilder()
    u = builder.add(Constant(1.0, name="u"))
    builder.add(d)
    builder.connect(u.output_ports[0], d.input_ports[0])
    top = builder.build()
    assert float(d.output_ports[0].eval(top.create_context())) == pytest.approx(2.75)


def test_reference_subdiagram_errors_say_what_is_wrong():
    with pytest.raises(ParameterError, match="ref_id nope not found"):
        ReferenceSubdiagram.create_diagram("nope", "x")
    ref = ReferenceSubdiagram.register(stage, [Parameter(name="k", value=2.0)])
    with pytest.raises(ParameterError, match="Parameter zz not found in parameter definitions"):
        ReferenceSubdiagram.create_diagram(ref, "x", instance_parameters={"zz": 1.0})
    assert isinstance(ParameterError("x"), ValueError)  # as 3.1's ValueError
    bad = ReferenceSubdiagram.register(lambda **kw: 3, [])
    with pytest.raises(BuildError, match="returned int, not a Diagram"):
        ReferenceSubdiagram.create_diagram(bad, "x")
    with pytest.raises(ParameterError, match="named Parameter"):
        ReferenceSubdiagram.register(stage, [3.0])
