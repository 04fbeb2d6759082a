"""Answers to everything: each reproduction of the review's section 4 gets an error naming the value and
what to do (never the SDK's bare "Error executing tool NAME"), and an exported script always compiles."""

from __future__ import annotations

import ast
import json

import anyio
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcp import Client

from jaxonomy.library.expression import ExpressionError, ExpressionODE, parse_expression
from jaxonomy.models.export import spec_to_python
from jaxonomy.models.spec import BlockSpec, ModelSpec
from mcp_server.errors import ToolError
from mcp_server.limits import Limits
from mcp_server.server import build_server
from mcp_server.values import check_arguments

WHERE = "ExpressionODE 'o', equation for x'"


@pytest.mark.parametrize("formula, needle", [
    ("1" + "0" * 400, "the number 100000000000...0000 (401 characters) in expression"),
    ("0x" + "f" * 300, "the number 0xffffffffff...ffff (302 characters) in expression"),
    ("1e400", "the number 1e400 in expression '1e400' is too large; numbers must be at most 1e+300"),
    ("10**400", "the power '10**400' in expression '10**400' overflows"),
    ("1e200*1e200", "the product '1e200*1e200' in expression '1e200*1e200' overflows"),
    ("x\ud800", "a lone surrogate (U+D800) at position 1 of expression"),
    ("x\x00", "the control character U+0000 at position 1"),
    ("-\uff58", "the non-ASCII character '\uff58' (U+FF58) at position 1"),
])
def test_formula_errors_name_the_value_and_the_limit(formula, needle):
    with pytest.raises(ExpressionError) as info:
        parse_expression(formula, {"x"}, WHERE)
    text = str(info.value)
    assert text.startswith(WHERE) and needle in text, text
    assert "nested too deeply" not in text


def test_full_width_names_never_merge_with_ascii_ones():
    # Python's parser folds 'ｘ' (U+FF58) to 'x': refused, instead of silently becoming the state x.
    with pytest.raises(ExpressionError, match=r"state name '\\uff58' is not a valid identifier; use ASCII"):
        ExpressionODE(states=["x", "\uff58"], equations=["-x", "-x"], name="o")
    with pytest.raises(ExpressionError, match="the non-ASCII character"):
        ExpressionODE(states=["x"], equations=["-\uff58"], name="o")
    assert float(parse_expression("2*x", {"x"})({"x": 1.5})) == 3.0  # ASCII formulas unchanged


def test_arguments_beyond_int64_or_with_lone_surrogates_are_named():
    with pytest.raises(ToolError, match=r"add_block: parameters\.off_value = 9223372036854775808 is outside the "
                                        r"64-bit integer range \(at most 9223372036854775807 in magnitude\); if you "
                                        r"mean a large number, write it as a float \(9\.22337e\+18\)"):
        check_arguments("add_block", {"parameters": {"off_value": 2**63}})
    with pytest.raises(ToolError, match=r"sweep: values\[1\]\[0\] = -100000\.\.\.\(31 digits\) is outside"):
        check_arguments("sweep", {"values": [[1], [-10**30]]})
    with pytest.raises(ToolError, match=r"create_model: description holds a lone surrogate \(U\+D800 at position 2\)"):
        check_arguments("create_model", {"name": "m", "description": "ab\ud800"})
    check_arguments("add_block", {"parameters": {"gain": 2**63 - 1, "flag": True, "x": [1.5, "text", None]}})


TEXT = st.text(st.characters(codec=None, exclude_categories=()), max_size=40)
NASTY = st.sampled_from(["\\x", "\\N{NOPE}", "\\u12", "\x00", '"""', "'''", "\\", '"', "\ud800", "\r", "\x0c",
                         "\u2028", "\U0001f600"])


@settings(max_examples=150, deadline=None)
@given(parts=st.lists(st.one_of(TEXT, NASTY), max_size=6), name=st.one_of(TEXT, NASTY))
def test_an_exported_script_always_compiles(parts, name):
    description = "".join(parts)
    block = name if name.strip() else "b"
    try:
        spec = ModelSpec(name="m", description=description,
                         blocks=[BlockSpec(name=block, type="Gain", parameters={"gain": 2.0})])
    except ValueError:
        spec = ModelSpec(name="m", description=description,
                         blocks=[BlockSpec(name="b", type="Gain", parameters={"gain": 2.0})])
    source = spec_to_python(spec)
    source.encode("utf-8")  # the script can be sent and written
    tree = ast.parse(source)  # raises SyntaxError if the export is broken
    compile(tree, "model.py", "exec")
    assert ast.get_docstring(tree, clean=False).startswith(description)


def test_block_names_never_fold_into_one_variable():
    with pytest.raises(ValueError, match="block name '\uff58' is not allowed"):
        BlockSpec(name="\uff58", type="Gain", parameters={"gain": 3.0})  # would fold into 'x' in Python
    spec = ModelSpec(name="m", blocks=[BlockSpec(name=n, type="Gain", parameters={"gain": 2.0})
                                       for n in ("a-b", "a_b", "x")])
    tree = ast.parse(spec_to_python(spec))
    build = next(node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name == "build")
    targets = [node.targets[0].id for node in ast.walk(build) if isinstance(node, ast.Assign)]
    assert len(targets) == len(set(targets)) == 4  # builder and three blocks


# -- through the server ----------------------------------------------------------------------------
async def _session(steps):
    async with Client(build_server(Limits(max_wall_time_s=60.0))) as client:
        return await steps(client)


def _text(result) -> str:
    return result.content[0].text if result.content else ""


def test_the_reproductions_answer_with_the_value_and_the_limit():
    async def steps(client):
        out = {}
        mid = (await client.call_tool("create_model", {"name": "m"})).structured_content["model_id"]

        async def add(block_type, name, parameters):
            return await client.call_tool("add_block", {"model_id": mid, "block_type": block_type, "name": name,
                                                        "parameters": parameters})
        out["int"] = await add("ExpressionODE", "o", {"states": ["x"], "equations": ["1" + "0" * 400]})
        out["hex"] = await add("ExpressionODE", "h", {"states": ["x"], "equations": ["0x" + "f" * 300]})
        out["surrogate formula"] = await add("ExpressionODE", "s", {"states": ["x"], "equations": ["x\ud800"]})
        out["relay"] = await add("Relay", "r", {"on_threshold": 0.5, "off_threshold": -0.5, "on_value": 1.0,
                                               "off_value": 9223372036854775808, "initial_state": 0.0})
        out["description"] = await client.call_tool("create_model", {"name": "d", "description": "a\ud800"})
        base = {"header_as_first_row": True, "data_columns": "value", "time_samples_as_column": True,
                "time_column": "time"}
        out["data file"] = await add("DataSource", "e", dict(base, file_name="/etc/passwd"))
        out["data inline"] = await add("DataSource", "f", {"data": [[0.0, 1.0], [1.0, "x"]]})
        out["import surrogate"] = await client.call_tool("import_model", {
            "spec": '{"name": "i", "description": "a\\ud800", "blocks": []}'})
        out["models"] = await client.call_tool("list_models", {})
        shapes = (await client.call_tool("create_model", {"name": "shapes"})).structured_content["model_id"]
        for block_type, name, parameters in (("Constant", "c", {"value": [1.0, 2.0]}),
                                             ("Gain", "g", {"gain": [1.0, 2.0, 3.0]})):
            await client.call_tool("add_block", {"model_id": shapes, "block_type": block_type, "name": name,
                                                 "parameters": parameters})
        await client.call_tool("connect", {"model_id": shapes, "source": "c.out_0", "target": "g.in_0"})
        out["shapes"] = await client.call_tool("simulate", {"model_id": shapes, "plot": False})
        return out

    out = anyio.run(_session, steps)
    for key in ("int", "hex", "surrogate formula", "relay", "description", "data file", "data inline"):
        assert out[key].is_error, key
        assert not _text(out[key]).strip().endswith(("add_block", "create_model")), _text(out[key])
        assert "not a model-level parameter" not in _text(out[key]), _text(out[key])
    assert "the number 100000000000...0000 (401 characters)" in _text(out["int"])
    assert "numbers must be at most 1e+300 in magnitude" in _text(out["hex"])
    assert "parameters.equations[0] holds a lone surrogate (U+D800 at position 1)" in _text(out["surrogate formula"])
    assert "nested too deeply" not in _text(out["surrogate formula"])
    assert ("parameters.off_value = 9223372036854775808 is outside the 64-bit integer range"
            in _text(out["relay"]))
    assert "description holds a lone surrogate" in _text(out["description"])
    assert "DataSource 'e': file_name='/etc/passwd': this server reads no files" in _text(out["data file"])
    assert "DataSource 'f': data is not a table of numbers" in _text(out["data inline"])
    assert "spec.description holds a lone surrogate (U+D800 at position 1)" in _text(out["import surrogate"])
    assert [m["name"] for m in json.loads(_text(out["models"]))["models"]] == ["m"]  # failed calls changed nothing
    assert out["shapes"].is_error and "Gain 'g'" in _text(out["shapes"]), _text(out["shapes"])  # names the block
    assert "(3,), (2,)" in _text(out["shapes"])


def test_exports_of_descriptions_with_escapes_compile_and_keep_the_text():
    descriptions = ["a\\x b", "\\N{NOPE}", "\\u12", "nul\x00byte", 'quote """ end"']

    async def steps(client):
        sources = []
        for text in descriptions:
            mid = (await client.call_tool("create_model", {"name": "m", "description": text})).structured_content[
                "model_id"]
            await client.call_tool("add_block", {"model_id": mid, "block_type": "Gain", "name": "g",
                                                 "parameters": {"gain": 2.0}})
            result = await client.call_tool("export_model", {"model_id": mid, "format": "python"})
            assert not result.is_error, _text(result)
            sources.append(result.structured_content["content"])
        return sources

    for text, source in zip(descriptions, anyio.run(_session, steps)):
        tree = ast.parse(source)
        assert ast.get_docstring(tree, clean=False).startswith(text)


def test_end_times_out_of_range_are_refused_at_once():
    # NaN and Infinity cannot be sent as JSON by this client (they arrive as null); the stdio test sends them raw.
    async def steps(client):
        mid = (await client.call_tool("create_model", {"name": "m"})).structured_content["model_id"]
        await client.call_tool("add_block", {"model_id": mid, "block_type": "Integrator", "name": "x",
                                             "parameters": {"initial_state": 0.0}})
        answers = {}
        for label, stop in (("huge", 1e300), ("negative", -1.0), ("zero", 0.0)):
            answers[label] = await client.call_tool("simulate", {"model_id": mid, "stop_time": stop, "plot": False})
        return answers

    answers = anyio.run(_session, steps)
    for label, result in answers.items():
        assert result.is_error, (label, _text(result))
    assert "above the server's limit of 1e+06 s" in _text(answers["huge"])
    assert "greater than 0" in _text(answers["negative"]) and "greater than 0" in _text(answers["zero"])


def test_runs_too_big_for_the_budget_are_refused_before_they_compile():
    # A 1 MB session budget (131,072 float64 values) and a 1,000-element state: the recording of
    # 10,001 samples, a 16-member sweep and the BDF Jacobian are each estimated from shapes and refused.
    n = 1000
    spec = {"name": "big", "stop_time": 100.0, "solver": {"max_step": 0.01},
            "blocks": [{"name": "c", "type": "Constant", "parameters": {"value": [1.0] * n}},
                       {"name": "x", "type": "Integrator", "parameters": {"initial_state": [0.0] * n}}],
            "connections": [{"source": "c.out_0", "target": "x.in_0"}]}

    async def steps(client):
        mid = (await client.call_tool("import_model", {"spec": spec})).structured_content["model_id"]
        return [await client.call_tool("simulate", {"model_id": mid, "plot": False}),
                await client.call_tool("simulate", {"model_id": mid, "plot": False, "solver": "bdf",
                                                    "stop_time": 0.01}),
                await client.call_tool("sweep", {"model_id": mid, "parameter": "c.value", "stop_time": 0.01,
                                                 "signals": ["x.out_0"], "values": [[float(i)] * n for i in range(9)]})]

    async def session():
        async with Client(build_server(Limits(max_memory_mb_per_session=1.0, max_wall_time_s=60.0))) as client:
            return await steps(client)

    record, jacobian, sweep = anyio.run(session)
    assert "recording 2 port(s) of 2,000 values at 10,001 samples needs about 20,002,000 array elements" in \
        _text(record) and "the limit here is 131,072 (1 MB)" in _text(record)
    assert "the implicit solver's Jacobian of 1,000 states needs about 2,000,000" in _text(jacobian)
    assert "at 16 members x 401 samples needs about 12,832,000" in _text(sweep)
