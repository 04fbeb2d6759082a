"""Advice in errors and validation names only things that exist and fixes that help (issue: a self-loop
proposed as a fix, suggestions of blocks unusable over MCP, advice about a model never created)."""

from __future__ import annotations

from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec
from jaxonomy.models.validate import validate_spec


def test_validate_never_proposes_a_self_loop():
    spec = ModelSpec(name="loop", blocks=[BlockSpec(type="Gain", name="g", parameters={"gain": 2.0})])
    (problem,) = validate_spec(spec)
    assert problem.kind == "unconnected_input" and problem.block == "g"
    assert "g.out_0" not in problem.fix and "add a source block" in problem.fix
    # With another free output, that one is proposed.
    spec = ModelSpec(name="loop", blocks=[BlockSpec(type="Gain", name="g", parameters={"gain": 2.0}),
                                          BlockSpec(type="Constant", name="c", parameters={"value": 1.0})])
    (problem,) = validate_spec(spec)
    assert problem.fix.startswith("connect('c.out_0', 'g.in_0')") and "g.out_0" not in problem.fix


def test_validate_with_a_wired_block_proposes_the_free_output_of_another():
    spec = ModelSpec(name="chain", blocks=[
        BlockSpec(type="Constant", name="c", parameters={"value": 1.0}),
        BlockSpec(type="Gain", name="a", parameters={"gain": 2.0}),
        BlockSpec(type="Gain", name="b", parameters={"gain": 2.0}),
    ], connections=[ConnectionSpec(source="c.0", target="a.0")])
    (problem,) = validate_spec(spec)
    assert problem.block == "b" and problem.fix.startswith("connect('a.out_0', 'b.in_0')")
