"""The worker process: a time-out stops the work, a crash or a memory blow-up costs only the worker."""

from __future__ import annotations

import dataclasses
import os

import anyio
import pytest

from mcp_server.errors import ToolError
from mcp_server.execution import Workers, resident_mb, runs_in_process
from mcp_server.limits import Limits

import security_ops as ops


def _workers(**kw) -> Workers:
    kw.setdefault("worker_preload", False)  # these operations need no JAX up front: fast restarts
    return Workers(dataclasses.replace(Limits(), **kw))


def test_only_marked_top_level_functions_go_to_the_process():
    assert runs_in_process(ops.add)
    assert not runs_in_process(lambda: None)
    assert not runs_in_process(_workers)


def test_worker_process_round_trip_timeout_crash_and_memory():
    workers = _workers(max_wall_time_s=120.0, max_worker_memory_mb=400.0)

    async def main():
        first = await workers.run(ops.add, 1.0, 2.0)
        assert first["sum"] == 3.0 and first["pid"] != os.getpid()
        again = await workers.run(ops.add, 2.0, 2.0)
        assert again["pid"] == first["pid"]  # persistent: the same process serves the next call
        assert await workers.run(ops.jax_sum, 5) == 10.0
        # Errors raised inside keep their message; unexpected ones say what to do.
        with pytest.raises(ToolError, match="^Gain 'k': gain must be finite"):
            await workers.run(ops.fail_user)
        with pytest.raises(ToolError, match="computation failed \\(RuntimeError: boom inside\\)"):
            await workers.run(ops.fail_internal)

        # An abort (like XLA's "Check failed") costs the worker, not this process.
        with pytest.raises(ToolError, match="stopped the worker process \\(killed by signal SIGABRT\\)"):
            await workers.run(ops.abort)
        # Resident memory above the cap: killed while it grows.
        with pytest.raises(ToolError, match="above the worker's limit of 400 MB"):
            await workers.run(ops.grow, 2000)
        assert (await workers.run(ops.add, 0.5, 0.5))["sum"] == 1.0
        assert workers.processes.restarts == 2

    try:
        anyio.run(main)
    finally:
        pids = workers.processes.pids
        workers.close()
        assert all(resident_mb(p) == 0.0 for p in pids)


def test_timed_out_or_cancelled_call_kills_the_worker():
    workers = _workers(max_wall_time_s=2.0)

    async def main():
        first = await workers.run(ops.add, 1.0, 1.0)
        # A time-out kills the worker (the work stops) and the next call gets a fresh one.
        with pytest.raises(ToolError, match="wall-time limit of 2 s \\(it was stopped\\)"):
            await workers.run(ops.sleep_forever, what="simulation")
        assert resident_mb(first["pid"]) == 0.0
        await workers.run(ops.add, 1.0, 1.0)
        pid = workers.processes.pids[0]
        assert pid != first["pid"]
        with anyio.move_on_after(1.0):
            await workers.run(ops.sleep_forever)
        assert resident_mb(pid) == 0.0  # the outer cancellation (the watchdog) stopped the work too
        assert (await workers.run(ops.add, 1.0, 1.0))["pid"] != pid

    try:
        anyio.run(main)
    finally:
        workers.close()


def test_light_work_that_hangs_is_abandoned_with_a_message():
    import threading

    workers = _workers(max_light_time_s=0.5)
    release = threading.Event()

    async def main():
        with pytest.raises(ToolError, match="the add_block did not finish within 0.5 s"):
            await workers.light(release.wait, 30.0, what="add_block")

    try:
        anyio.run(main)
    finally:
        release.set()


def test_a_worker_that_holds_most_of_its_cap_between_calls_is_replaced_before_the_next():
    """Caches that grew over a long session must not make the next call fail at the cap."""
    workers = _workers(max_wall_time_s=120.0, max_worker_memory_mb=800.0)

    async def main():
        small = await workers.run(ops.hold, 10)
        assert (await workers.run(ops.add, 1.0, 1.0))["pid"] == small  # grew little: kept
        child = workers.processes._children[0]
        big = await workers.run(ops.hold, 20 + int(0.5 * (800 - child.ready_mb)))
        assert big == small
        after = await workers.run(ops.add, 1.0, 2.0)
        assert after["sum"] == 3.0 and after["pid"] != big
        assert workers.processes.recycled == 1 and workers.processes.restarts == 0

    try:
        anyio.run(main)
    finally:
        pids = workers.processes.pids
        workers.close()
        assert all(resident_mb(p) == 0.0 for p in pids)
