"""The first calls of a fresh server never hang, and no tool call can wait forever.

A background warm-up thread importing matplotlib while a worker initialised XLA deadlocked
the server on its first calls; warm-up now runs beside the protocol handshake and the catalog
tools only, and every other tool call waits for it (mcp_server/server.py, `warm_up`). These
tests start fresh `jaxonomy-mcp` processes (bounded in number, a deadline on every answer,
stopped by PID) and fire create_model + add_block(PID) + simulate at once.
"""

from __future__ import annotations

import anyio
import pytest
from mcp import Client

from mcp_server.limits import Limits
from mcp_server.server import build_server
from stdio_client import StdioServer, first_calls

PER_PROCESS_TIMEOUT_S = 180.0  # a loaded 2-core CI machine; a hang is forever


def _fresh_processes(count: int, tmp_path) -> None:
    for i in range(count):
        # One XLA cache for the repeats: the race was in start-up, not in compiling the model.
        with StdioServer("--compile-cache", str(tmp_path / "cache")) as server:
            try:
                times = first_calls(server, PER_PROCESS_TIMEOUT_S)
            finally:
                server.stop()
            assert set(times) >= {"create_model", "add_block", "simulate"}, (i, times)
            assert not server.alive()


def test_a_fresh_server_answers_its_first_calls(tmp_path):
    _fresh_processes(1, tmp_path)


@pytest.mark.slow
def test_many_fresh_servers_answer_their_first_calls(tmp_path):
    _fresh_processes(8, tmp_path)


def test_the_watchdog_answers_a_call_that_never_returns_and_the_loop_keeps_serving():
    limits = Limits(max_call_time_s=1.0)
    server = build_server(limits)

    @server.tool()
    async def hang() -> str:
        """A tool that waits forever (as a call stuck on a lock or a thread that never returns)."""
        await anyio.sleep(3600)
        return "never"

    async def main():
        with anyio.fail_after(60):
            return await session()

    async def session():
        async with Client(server) as client:
            results = {}

            async def hung():
                results["hang"] = await client.call_tool("hang", {})

            async with anyio.create_task_group() as tg:
                tg.start_soon(hung)
                await anyio.sleep(0.1)
                # Meanwhile other calls and pings are answered.
                assert (await client.list_tools()).tools  # ping is gone from protocol 2026-07-28; stdio tests ping
                listed = await client.call_tool("list_blocks", {"query": "PID"})
                assert not listed.is_error
                results["listed"] = True
            return results

    results = anyio.run(main)
    answer = results["hang"]
    assert answer.is_error
    assert "hang did not finish within the server's 1 s limit for one call" in answer.content[0].text
    assert results["listed"]


def test_only_the_catalog_tools_answer_while_the_warm_up_runs():
    """The gate that keeps tool calls off the warm-up thread: list_blocks answers at once, a tool that may
    touch JAX waits until the warm-up is done, then answers."""
    server = build_server(Limits())

    async def main():
        with anyio.fail_after(60):
            async with Client(server) as client:
                server.warmed.clear()  # as if the lifespan's warm-up were still running
                listed = await client.call_tool("list_blocks", {"category": "sources"})
                assert not listed.is_error
                done = []

                async def create():
                    done.append(await client.call_tool("create_model", {"name": "gate"}))

                async with anyio.create_task_group() as tg:
                    tg.start_soon(create)
                    await anyio.sleep(0.5)
                    assert not done, "create_model ran beside the warm-up"
                    server.warmed.set()
                assert not done[0].is_error

    anyio.run(main)
