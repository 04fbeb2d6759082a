"""`tool_specs/`: each tool's name, description, annotations and input schema as tools/list sends them, and
the schema of its answer (with every field described; served as the resource `jaxonomy://answers/{tool}`,
not sent in tools/list), from the live server.

```
python -m mcp_server.specs          # rewrite tool_specs/ from the server
python -m mcp_server.specs --check  # exit 1 when the files differ (the test suite does this)
```
`model_spec.schema.json` beside them is the JSON Schema of the declarative model spec.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import anyio

__all__ = ["SPECS_DIR", "live_specs", "written_specs", "write_specs"]

SPECS_DIR = pathlib.Path(__file__).resolve().parents[1] / "tool_specs"


async def _tools(server) -> list:
    from mcp import Client

    async with Client(server) as client:
        return (await client.list_tools()).tools


def live_specs() -> dict[str, dict]:
    """{file name: content} for every tool and the model spec schema."""
    from jaxonomy.models.spec import model_json_schema

    from .server import build_server

    server = build_server()
    out = {}
    for tool in anyio.run(_tools, server):
        annotations = tool.annotations.model_dump(exclude_none=True) if tool.annotations else {}
        out[f"{tool.name}.json"] = {
            "name": tool.name, "description": tool.description, "annotations": annotations,
            "input_schema": tool.input_schema, "answer_schema": server.answer_schemas.get(tool.name),
        }
    out["model_spec.schema.json"] = model_json_schema()
    return out


def _dump(content: dict) -> str:
    return json.dumps(content, indent=2, sort_keys=True) + "\n"


def written_specs(folder: pathlib.Path = SPECS_DIR) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}


def write_specs(folder: pathlib.Path = SPECS_DIR) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    specs = live_specs()
    for stale in set(written_specs(folder)) - set(specs):
        (folder / stale).unlink()
    for name, content in specs.items():
        (folder / name).write_text(_dump(content))
    return sorted(specs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mcp_server.specs", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    if args.check:
        live, written = live_specs(), written_specs()
        drift = sorted(n for n in set(live) | set(written) if live.get(n) != written.get(n))
        for name in drift:
            print(f"tool_specs/{name} differs from the live server", file=sys.stderr)
        return 1 if drift else 0
    for name in write_specs():
        print(f"tool_specs/{name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
