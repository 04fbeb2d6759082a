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


def _call(tool, arguments):
    import anyio
    from mcp import Client

    from mcp_server import build_server

    async def main():
        async with Client(build_server()) as client:
            result = await client.call_tool(tool, arguments)
            models = (await client.call_tool("list_models", {})).structured_content["models"]
            return result, models

    return anyio.run(main)


def test_failed_import_advises_fixing_the_spec_not_a_model_that_does_not_exist():
    result, models = _call("import_model", {"spec": {"name": "x", "blocks": [
        {"type": "Gain", "name": "g", "parameters": {"gian": 2.0}}]}})
    text = result.content[0].text
    assert result.is_error and models == []
    assert "did you mean gain" in text and "correct block 'g' in the spec and call import_model again" in text
    assert "set_parameters" not in text and "remove_block" not in text


def test_unknown_type_suggests_usable_blocks_other_tools_names_first():
    from jaxonomy.library.catalog import catalog

    result, _ = _call("describe_block", {"block_type": "PIDController"})
    text = result.content[0].text
    assert result.is_error and "closest: PID," in text
    suggested = text.split("closest: ")[1].split(".")[0].split(", ")
    assert all(catalog()[name].mcp for name in suggested)
    result, _ = _call("describe_block", {"block_type": "Conditionl"})
    assert "Conditional" not in result.content[0].text  # needs Python code: never offered over MCP


def test_random_number_takes_the_distribution_parameters_describe_block_names():
    from jaxonomy.models.build import make_block

    desc, _ = _call("describe_block", {"block_type": "RandomNumber"})
    assert "'normal' takes loc and scale" in desc.structured_content["description"]
    block = make_block(BlockSpec(type="RandomNumber", name="n", parameters={
        "dt": 0.1, "distribution": "normal", "loc": 1.0, "scale": "s"}), {"s": 2.0})
    assert float(block.dynamic_parameters["loc"]) == 1.0 and float(block.dynamic_parameters["scale"]) == 2.0
    result, models = _call("import_model", {"spec": {"name": "x", "blocks": [{"type": "RandomNumber", "name": "n",
                                                                              "parameters": {"dt": 0.1, "sclae": 2.0}}]}})
    assert result.is_error and models == []
    assert "no parameter(s) ['sclae']" in result.content[0].text and "'scale'" in result.content[0].text
