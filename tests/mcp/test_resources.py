"""Resources (SKILL.md, block references, answer schemas) and prompts (the canonical tasks), through the SDK
client; and the size of tools/list."""

from __future__ import annotations

import json

import anyio
from mcp import Client

from mcp_server import build_server
from mcp_server.guides import CANONICAL_TASKS, SKILL_PATH
from mcp_server.transcripts import TRANSCRIPTS_DIR

TOOLS_LIST_BUDGET = 16 * 1024  # bytes of the tools/list result, every registered tool included


def run(fn):
    async def main():
        async with Client(build_server()) as client:
            return await fn(client)

    return anyio.run(main)


def test_tools_list_fits_its_budget_with_every_registered_tool():
    async def main(client):
        return await client.list_tools(), sorted(build_server()._tool_manager._tools)  # noqa: SLF001

    listed, registered = run(main)
    assert sorted(t.name for t in listed.tools) == registered  # nothing registered is left out of the count
    size = len(listed.model_dump_json(by_alias=True, exclude_none=True))
    assert size <= TOOLS_LIST_BUDGET, f"tools/list is {size} bytes"
    for tool in listed.tools:
        assert tool.output_schema is None and "\n" not in tool.description, tool.name


def test_skill_block_references_and_answer_schemas_are_served():
    async def main(client):
        resources = {str(r.uri) for r in (await client.list_resources()).resources}
        templates = {t.uri_template for t in (await client.list_resource_templates()).resource_templates}
        skill = await client.read_resource("jaxonomy://skill")
        index = await client.read_resource("jaxonomy://blocks")
        pid = await client.read_resource("jaxonomy://blocks/PID")
        answer = await client.read_resource("jaxonomy://answers/simulate")
        return resources, templates, skill, index, pid, answer

    resources, templates, skill, index, pid, answer = run(main)
    assert {"jaxonomy://skill", "jaxonomy://blocks"} <= resources
    assert {"jaxonomy://blocks/{block_type}", "jaxonomy://answers/{tool}"} <= templates
    assert skill.contents[0].text == SKILL_PATH.read_text()
    assert "PID" in index.contents[0].text and "TransferFunction" in index.contents[0].text
    text = pid.contents[0].text
    assert text.startswith("### PID") and "`kp`" in text and "| input |" in text
    schema = json.loads(answer.contents[0].text)
    assert {"run_id", "signals", "events"} <= set(schema["properties"])
    assert schema["$defs"]["SignalSummary"]["properties"]["rms"]["description"]


def test_unknown_block_or_tool_resources_name_what_exists():
    async def main(client):
        out = []
        for uri in ("jaxonomy://blocks/PIDController", "jaxonomy://answers/simulat"):
            try:
                await client.read_resource(uri)
                out.append(None)
            except Exception as exc:  # noqa: BLE001 - the SDK raises the server's error
                out.append(str(exc))
        return out

    block, tool = run(main)
    assert block and "jaxonomy://blocks lists them" in block
    assert tool and "simulate" in tool


def test_prompts_are_the_canonical_tasks_each_with_its_transcript():
    async def main(client):
        prompts = {p.name: p for p in (await client.list_prompts()).prompts}
        got = {name: await client.get_prompt(name) for name in prompts}
        return prompts, got

    prompts, got = run(main)
    assert set(prompts) == set(CANONICAL_TASKS) and len(prompts) == 6
    for name, result in got.items():
        assert not prompts[name].arguments
        assert result.messages[0].role == "user"
        assert result.messages[0].content.text == CANONICAL_TASKS[name][1]
        assert (TRANSCRIPTS_DIR / f"{name}.jsonl").exists(), name
