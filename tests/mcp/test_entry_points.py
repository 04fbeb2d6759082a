"""The seed's documented entry points: `python -m jaxonomy.mcp.server` serves every tool, `jaxonomy_cli run
--model path` simulates a file, the `[safe]` and `[nmpc]` extras exist, and LICENSE is the declared MIT."""

from __future__ import annotations

import sys
import tomllib

import anyio
from mcp import Client, StdioServerParameters

from jaxonomy.cli import main
from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec

from .conftest import ROOT, server_command


def test_python_m_jaxonomy_mcp_server_serves_every_tool():
    _, _, env = server_command()
    params = StdioServerParameters(command=sys.executable, args=["-m", "jaxonomy.mcp.server"], env=env,
                                   cwd=str(ROOT))

    async def run():
        async with Client(params, read_timeout_seconds=120) as client:
            tools = {t.name for t in (await client.list_tools()).tools}
            blocks = await client.call_tool("list_blocks", {"category": "sources"})
            return tools, blocks

    tools, blocks = anyio.run(run)
    assert {"simulate", "fit_parameters", "linearize", "sweep", "get_signal", "add_block"} <= tools
    assert not blocks.is_error


def test_jaxonomy_cli_run_with_model_option(tmp_path, capsys):
    spec = ModelSpec(name="decay", stop_time=2.0, blocks=[
        BlockSpec(type="Constant", name="u", parameters={"value": 1.0}),
        BlockSpec(type="ExpressionODE", name="x", parameters={"states": ["x"], "equations": ["u - x"],
                                                               "inputs": ["u"]}),
    ], connections=[ConnectionSpec(source="u.0", target="x.u")])
    path = tmp_path / "model.json"
    path.write_text(spec.model_dump_json())
    assert main(["run", "--model", str(path)]) == 0
    out = capsys.readouterr().out
    assert "x.out_0: final=0.864665" in out  # 1 - exp(-2)
    assert main(["run"]) == 2
    assert "give the model spec file" in capsys.readouterr().err


def test_scripts_extras_and_licence():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["scripts"]["jaxonomy_cli"] == "jaxonomy.cli:main"
    assert {"safe", "nmpc"} <= set(project["optional-dependencies"])
    assert project["license"] == {"text": "MIT"}
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
