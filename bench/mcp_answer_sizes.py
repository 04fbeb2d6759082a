"""Sizes an agent reads: tools/list bytes, and per canonical task the calls after the catalog look-up and
the largest answer (text bytes), by replaying transcripts/task_*.jsonl against the in-memory server.

```
python bench/mcp_answer_sizes.py            # every canonical task
python bench/mcp_answer_sizes.py task_pid_step
```
"""

from __future__ import annotations

import pathlib
import sys

import anyio

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from mcp import Client  # noqa: E402

from mcp_server import build_server  # noqa: E402
from mcp_server.guides import CANONICAL_TASKS  # noqa: E402
from mcp_server.transcripts import TRANSCRIPTS_DIR, load_transcript, replay  # noqa: E402

CATALOG_TOOLS = {"list_blocks", "describe_block"}


async def _tools_list_bytes() -> tuple[int, int]:
    async with Client(build_server()) as client:
        listed = await client.list_tools()
    return len(listed.model_dump_json(by_alias=True, exclude_none=True)), len(listed.tools)


async def _task(name: str):
    async with Client(build_server()) as client:
        return await replay(client.call_tool, load_transcript(TRANSCRIPTS_DIR / f"{name}.jsonl"))


def main(argv: list[str]) -> int:
    size, n = anyio.run(_tools_list_bytes)
    print(f"tools/list: {size} bytes for {n} tools")
    print("| task | calls after catalog | largest answer (B) | catalog answer (B) | checks |")
    print("|---|---|---|---|---|")
    failed = 0
    for name in argv or list(CANONICAL_TASKS):
        outcomes = anyio.run(_task, name)
        calls = [o for o in outcomes if o.tool not in CATALOG_TOOLS]
        catalog = [len(o.text.encode()) for o in outcomes if o.tool in CATALOG_TOOLS]
        bad = [f"{o.tool}: {'; '.join(o.failures)}" for o in outcomes if o.failures]
        failed += bool(bad)
        print(f"| {name} | {len(calls)} ({', '.join(o.tool for o in calls)}) | "
              f"{max(len(o.text.encode()) for o in calls)} | {max(catalog, default=0)} | "
              f"{'pass' if not bad else 'FAIL ' + ' | '.join(bad)[:300]} |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
