"""The server through a real client: tool contract, error paths, limits, sessions and concurrency."""

from __future__ import annotations

import json
import subprocess
import sys
from functools import partial

import anyio
import numpy as np
import pytest
import scipy.signal
from mcp import Client

from mcp_server import Limits, build_server
from mcp_server.sessions import SessionRegistry

from .conftest import ROOT, server_command

TOOLS = {
    # name: (read_only, destructive, idempotent)
    "list_blocks": (True, None, None), "describe_block": (True, None, None), "list_models": (True, None, None),
    "get_model": (True, None, None), "export_model": (True, None, None), "validate_model": (True, None, None),
    "get_signal": (True, None, None), "linearize": (True, None, None), "sweep": (True, None, None),
    "create_model": (False, False, False), "import_model": (False, False, False), "simulate": (False, False, False),
    "add_block": (False, False, True), "connect": (False, False, True),
    "delete_model": (False, True, True), "remove_block": (False, True, True), "set_parameters": (False, True, True),
    "disconnect": (False, True, True), "fit_parameters": (False, True, False),
    "compare_signals": (True, None, None), "uncertainty": (True, None, None), "sensitivity": (True, None, None),
}
UNDESCRIBED = {"seed", "sampler", "statistic", "method"}  # enums and a seed: the name and values say it
HINT_DEFAULTS = {"read_only_hint": False, "destructive_hint": True, "idempotent_hint": False}  # MCP's


def run(fn, *args, limits: Limits | None = None):
    """Run `await fn(client, *args)` against a fresh in-memory server."""

    async def main():
        async with Client(build_server(limits)) as client:
            return await fn(client, *args)

    return anyio.run(main)


async def call(client, tool: str, /, **arguments):
    return await client.call_tool(tool, arguments)


async def build_pid_loop(client, kp=10.0) -> str:
    r = await call(client, "create_model", name="loop")
    mid = r.structured_content["model_id"]
    for name, block_type, params in [
        ("ref", "Step", {"step_time": 0.0}), ("err", "Adder", {"n_in": 2, "operators": "+-"}),
        ("pid", "PID", {"kp": kp, "ki": 5.0, "kd": 2.0, "n": 100.0}),
        ("plant", "TransferFunction", {"num": [1.0], "den": [1.0, 0.5, 2.0]}),
    ]:
        r = await call(client, "add_block", model_id=mid, block_type=block_type, name=name, parameters=params)
        assert not r.is_error, r.content[0].text
    for src, dst in [("ref.0", "err.0"), ("plant.0", "err.1"), ("err.0", "pid.0"), ("pid.0", "plant.0")]:
        r = await call(client, "connect", model_id=mid, source=src, target=dst)
        assert not r.is_error, r.content[0].text
    return mid


def test_tools_are_described_and_annotated_truthfully():
    async def main(client):
        return (await client.list_tools()).tools

    tools = {t.name: t for t in run(main)}
    assert set(tools) == set(TOOLS)
    for name, (read_only, destructive, idempotent) in TOOLS.items():
        tool = tools[name]
        assert tool.description and len(tool.description) > 40, name
        # tools/list leaves out hints at MCP's default value; read them as a client does
        hint = {k: d if getattr(tool.annotations, k) is None else getattr(tool.annotations, k)
                for k, d in HINT_DEFAULTS.items()}
        assert hint["read_only_hint"] is read_only, name
        assert tool.annotations.open_world_hint is False, name
        if not read_only:
            assert hint["destructive_hint"] is destructive, name
            assert hint["idempotent_hint"] is idempotent, name
        for arg, schema in tool.input_schema.get("properties", {}).items():
            assert schema.get("description") or arg in UNDESCRIBED, f"{name}.{arg} has no description"


@pytest.mark.parametrize("solver", [None, "tsit5", "bdf"])
def test_pid_step_response_matches_scipy(solver):
    """The closed loop T = C P / (1 + C P) of the PID on 1/(s^2 + 0.5 s + 2), against
    scipy.signal, with the model's solver and with the simulate tool's choices."""

    async def main(client):
        mid = await build_pid_loop(client)
        extra = {} if solver is None else {"solver": solver}
        r = await call(client, "simulate", model_id=mid, stop_time=10.0, signals=["plant.out_0"], **extra)
        run_id = r.structured_content["run_id"]
        s = await call(client, "get_signal", run_id=run_id, signal="plant.out_0", max_points=400)
        return r.structured_content, s.structured_content

    summary, signal = run(main)
    kp, ki, kd, n = 10.0, 5.0, 2.0, 100.0
    # C(s) = kp + ki/s + kd n s/(s+n) = ((kp + kd n) s^2 + (kp n + ki) s + ki n) / (s (s + n))
    c_num = np.array([kp + kd * n, kp * n + ki, ki * n])
    c_den = np.array([1.0, n, 0.0])
    p_num, p_den = np.array([1.0]), np.array([1.0, 0.5, 2.0])
    num = np.polymul(c_num, p_num)
    den = np.polyadd(np.polymul(c_den, p_den), num)
    t = np.asarray(signal["time"])
    grid = np.linspace(0.0, 10.0, 20001)
    _, y = scipy.signal.step((num, den), T=grid)
    np.testing.assert_allclose(signal["values"], np.interp(t, grid, y), atol=2e-4)
    ref = y[-1]
    overshoot = (y.max() - ref) / ref * 100
    plant = summary["signals"]["plant.out_0"]
    assert plant["overshoot_percent"] == pytest.approx(overshoot, abs=0.3)
    assert plant["final"] == pytest.approx(ref, abs=1e-3)


def test_warm_simulation_reuses_the_compiled_program():
    async def main(client):
        mid = await build_pid_loop(client)
        first = await call(client, "simulate", model_id=mid, stop_time=5.0, signals=["plant.out_0"], plot=False)
        await call(client, "set_parameters", model_id=mid, block="pid", parameters={"kp": 12.0})
        second = await call(client, "simulate", model_id=mid, stop_time=5.0, signals=["plant.out_0"], plot=False)
        await call(client, "set_parameters", model_id=mid, block="plant", parameters={"den": [1.0, 1.0, 2.0]})
        third = await call(client, "simulate", model_id=mid, stop_time=5.0, signals=["plant.out_0"], plot=False)
        return [r.structured_content for r in (first, second, third)]

    first, second, third = run(main)
    assert first["recompiled"] is True
    assert second["recompiled"] is False  # a dynamic parameter: same program
    assert second["signals"]["plant.out_0"]["max"] != first["signals"]["plant.out_0"]["max"]
    assert third["recompiled"] is True  # den is static: a new structure


MUTATIONS = [
    ("add_block", dict(block_type="Gian", name="g", parameters={"gain": 1.0}), "closest: Gain"),
    ("add_block", dict(block_type="Gain", name="pid", parameters={"gain": 1.0}), "already has a block named 'pid'"),
    ("add_block", dict(block_type="Gain", name="a.b", parameters={"gain": 1.0}), "no '.'"),
    ("add_block", dict(block_type="TransferFunction", name="tf", parameters={"num": [1, 2, 3], "den": [1, 1]}),
     "improper"),
    ("remove_block", dict(name="nope"), "no block named 'nope'"),
    ("set_parameters", dict(block="pid", parameters={"kq": 1.0}), "no parameter 'kq'"),
    ("set_parameters", dict(block="pid", parameters={"n": -1.0}), "must be positive"),
    ("set_parameters", dict(block="plant", parameters={"den": "oops"}), "not a model-level parameter"),
    ("connect", dict(source="pid.out_0", target="plant.in_0"), "already connected to 'pid.out_0'"),
    ("connect", dict(source="pid.out_7", target="plant.in_0"), "no output port 'out_7'"),
    ("connect", dict(source="pid", target="plant.in_0"), "must look like 'block.port'"),
    ("disconnect", dict(target="ref.in_0"), "no input port 'in_0'"),
    ("fit_parameters", dict(parameters=["plant.num"], data={"time": [0, 1, 2], "plant.out_0": [0, 1, 1]},
                            apply=True), "static parameter"),
    ("fit_parameters", dict(parameters=["pid.kp"], data={"time": [0, 1, 2], "plant.out_0": [0, 1]}, apply=True),
     "has 2 values but 'time' has 3"),
]


@pytest.mark.parametrize("tool, arguments, message", MUTATIONS, ids=[f"{m[0]}-{k}" for k, m in enumerate(MUTATIONS)])
def test_failed_edits_leave_the_model_exactly_as_it_was(tool, arguments, message):
    async def main(client):
        mid = await build_pid_loop(client)
        before = (await call(client, "export_model", model_id=mid)).structured_content["content"]
        result = await call(client, tool, model_id=mid, **arguments)
        after = (await call(client, "export_model", model_id=mid)).structured_content["content"]
        return result, before, after

    result, before, after = run(main)
    assert result.is_error
    first_line = result.content[0].text.splitlines()[0]
    assert message in first_line
    assert after == before


def test_malformed_oversized_and_hostile_requests_get_clear_errors_and_the_server_stays_up():
    limits = Limits(max_spec_bytes=2_000, max_stop_time=100.0, max_points=50, max_sweep_values=3)

    async def main(client):
        mid = await build_pid_loop(client)
        out = {
            "wrong type": await call(client, "simulate", model_id=mid, stop_time="soon"),
            "missing argument": await call(client, "add_block", model_id=mid, name="x"),
            "negative time": await call(client, "simulate", model_id=mid, stop_time=-1.0),
            "oversized spec": await call(client, "import_model", spec={"name": "big", "description": "x" * 5000}),
            "oversized parameters": await call(client, "add_block", model_id=mid, block_type="Constant",
                                               name="c", parameters={"value": [0.5] * 1000}),
            "stop time": await call(client, "simulate", model_id=mid, stop_time=1e6),
            "points": await call(client, "get_signal", run_id="r1", signal="plant.out_0", max_points=500),
            "sweep size": await call(client, "sweep", model_id=mid, parameter="pid.kp", values=[1, 2, 3, 4],
                                     signals=["plant.out_0"]),
            "import": await call(client, "add_block", model_id=mid, block_type="Expression", name="e",
                                 parameters={"expression": "__import__('os').getcwd()"}),
            "attribute": await call(client, "add_block", model_id=mid, block_type="Expression", name="e",
                                    parameters={"expression": "u.__class__"}),
            "exponent": await call(client, "add_block", model_id=mid, block_type="Expression", name="e",
                                   parameters={"expression": "9**9**9**9"}),
            "unknown tool": await call(client, "rm_rf", path="/"),
        }
        alive = await call(client, "list_blocks", category="sources")
        return out, alive

    out, alive = run(main, limits=limits)
    expected = {
        "wrong type": "stop_time", "missing argument": "block_type", "negative time": "greater than 0",
        "oversized spec": "the limit is 2000", "oversized parameters": "bytes; the limit is 2000",
        "stop time": "above the server's limit of 100",
        "points": "above the limit of 50", "sweep size": "the limit is 3", "import": "is not allowed",
        "attribute": "attribute access ('.__class__') is not allowed", "exponent": "is too large",
        "unknown tool": "rm_rf",
    }
    for key, text in expected.items():
        assert out[key].is_error, key
        assert text in out[key].content[0].text, (key, out[key].content[0].text)
    assert not alive.is_error and alive.structured_content["count"] > 5


def test_session_limits():
    limits = Limits(max_models_per_session=2, max_blocks_per_model=2, max_runs_per_session=2)

    async def main(client):
        m1 = (await call(client, "create_model", name="a")).structured_content["model_id"]
        await call(client, "create_model", name="b")
        third = await call(client, "create_model", name="c")
        await call(client, "add_block", model_id=m1, block_type="Constant", name="c", parameters={"value": 1.0})
        await call(client, "add_block", model_id=m1, block_type="Gain", name="g", parameters={"gain": 2.0})
        too_many = await call(client, "add_block", model_id=m1, block_type="Gain", name="h", parameters={"gain": 2.0})
        await call(client, "connect", model_id=m1, source="c.0", target="g.0")
        runs = [(await call(client, "simulate", model_id=m1, stop_time=1.0, plot=False)).structured_content["run_id"]
                for _ in range(3)]
        oldest = await call(client, "get_signal", run_id=runs[0], signal="g.out_0")
        newest = await call(client, "get_signal", run_id=runs[2], signal="g.out_0")
        return third, too_many, oldest, newest

    third, too_many, oldest, newest = run(main, limits=limits)
    assert "holds 2 models, the limit" in third.content[0].text
    assert "already has 2 blocks, the limit" in too_many.content[0].text
    assert oldest.is_error and "the oldest are dropped after 2" in oldest.content[0].text
    assert not newest.is_error and newest.structured_content["values"][-1] == 2.0


def test_idle_sessions_expire():
    now = [0.0]
    registry = SessionRegistry(Limits(idle_expiry_s=60.0, max_sessions=2), clock=lambda: now[0])
    a = registry.get("a")
    now[0] = 30.0
    assert registry.get("a") is a
    now[0] = 100.0
    registry.get("b")
    assert "a" not in registry.sessions  # idle for 70 s
    registry.get("c")
    registry.get("d")  # over max_sessions: the least recently used goes
    assert set(registry.sessions) == {"c", "d"}


def test_sessions_are_isolated_between_clients():
    server = build_server()

    async def main():
        async with Client(server) as one, Client(server) as two:
            mid = (await call(one, "create_model", name="mine")).structured_content["model_id"]
            theirs = await call(two, "get_model", model_id=mid)
            listed = (await call(two, "list_models")).structured_content["models"]
            return theirs, listed

    theirs, listed = anyio.run(main)
    assert theirs.is_error and listed == []


def test_32_concurrent_calls_from_4_clients_never_block_list_blocks():
    server = build_server(Limits(worker_threads=2))
    finished: list[str] = []

    async def client_session(k: int, results: list):
        async with Client(server) as client:
            mid = await build_pid_loop(client, kp=5.0 + k)

            async def one(tag: str, tool: str, /, **arguments):
                result = await call(client, tool, **arguments)
                finished.append(tag)
                results.append((tag, result))

            async with anyio.create_task_group() as tg:
                for j in range(4):
                    tg.start_soon(partial(one, f"sim{k}.{j}", "simulate", model_id=mid, stop_time=5.0 + j,
                                          plot=j == 0))
                await anyio.sleep(0)
                for j in range(2):
                    tg.start_soon(partial(one, f"list{k}.{j}", "list_blocks", query="integrator"))
                tg.start_soon(partial(one, f"get{k}", "get_model", model_id=mid))
                tg.start_soon(partial(one, f"val{k}", "validate_model", model_id=mid))

    async def main():
        results: list = []
        async with anyio.create_task_group() as tg:
            for k in range(4):
                tg.start_soon(client_session, k, results)
        return results

    results = anyio.run(main)
    assert len(results) == 32
    assert [tag for tag, r in results if r.is_error] == []
    # Every list_blocks answered while simulations were still queued or running.
    last_list = max(finished.index(t) for t in finished if t.startswith("list"))
    last_sim = max(finished.index(t) for t in finished if t.startswith("sim"))
    assert last_list < last_sim


def test_nothing_but_protocol_on_stdout():
    """A raw stdio session: every line the server writes to stdout is a JSON-RPC message, also while it
    compiles, simulates and plots, and after a malformed line."""
    command, args, env = server_command()
    requests = [
        {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
            "protocolVersion": "2025-06-18", "capabilities": {}, "clientInfo": {"name": "raw", "version": "0"}}},
        {"jsonrpc": "2.0", "method": "notifications/initialized"},
        {"jsonrpc": "2.0", "id": 2, "method": "tools/call", "params": {"name": "create_model",
                                                                       "arguments": {"name": "raw"}}},
        "{this is not json",
        {"jsonrpc": "2.0", "id": 3, "method": "tools/call", "params": {"name": "add_block", "arguments": {
            "model_id": "m1", "block_type": "ExpressionODE", "name": "ode",
            "parameters": {"states": ["x"], "equations": ["-x"], "initial_state": [1.0]}}}},
        {"jsonrpc": "2.0", "id": 4, "method": "tools/call", "params": {"name": "simulate", "arguments": {
            "model_id": "m1", "stop_time": 1.0}}},
    ]
    proc = subprocess.Popen([command, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, cwd=str(ROOT))
    received = []
    try:
        for message in requests:
            proc.stdin.write((message if isinstance(message, str) else json.dumps(message)) + "\n")
            proc.stdin.flush()
            if not isinstance(message, dict) or "id" not in message:
                continue
            while True:  # read until this request's answer; every line must be JSON-RPC
                line = proc.stdout.readline()
                assert line, "the server closed stdout"
                parsed = json.loads(line)
                assert parsed.get("jsonrpc") == "2.0"
                received.append(parsed)
                if parsed.get("id") == message["id"]:
                    break
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
    by_id = {m["id"]: m for m in received if "id" in m}
    assert {1, 2, 3, 4} <= set(by_id)
    simulate = by_id[4]["result"]
    assert simulate["isError"] is False
    assert simulate["structuredContent"]["signals"]["ode.out_0"]["final"] == pytest.approx(np.exp(-1.0),
                                                                                               rel=1e-5)
    assert any(c["type"] == "image" for c in simulate["content"])


def test_python_m_mcp_server_help():
    proc = subprocess.run([sys.executable, "-m", "mcp_server", "--help"], capture_output=True, text=True,
                          cwd=str(ROOT), timeout=60)
    assert proc.returncode == 0 and "--transport" in proc.stdout and "streamable-http" in proc.stdout


def test_fit_reports_progress_to_a_client_that_asks():
    t = np.linspace(0.0, 10.0, 200)
    y = np.where(t > 0.5, 2.0 * (1 - np.exp(-(t - 0.5) / 1.5)), 0.0)
    seen = []

    async def progress(value, total, message):
        seen.append((value, message))

    async def main(client):
        mid = (await call(client, "create_model", name="first_order")).structured_content["model_id"]
        await call(client, "add_block", model_id=mid, block_type="Step", name="u", parameters={"step_time": 0.5})
        await call(client, "add_block", model_id=mid, block_type="ExpressionODE", name="plant", parameters={
            "states": ["y"], "equations": ["(K*u - y)/tau"], "inputs": ["u"], "parameters": {"K": 1.0, "tau": 1.0}})
        await call(client, "connect", model_id=mid, source="u.0", target="plant.u")
        return await client.call_tool("fit_parameters", {
            "model_id": mid, "parameters": ["plant.K", "plant.tau"],
            "data": {"time": t.tolist(), "plant.out_0[0]": y.tolist()}}, progress_callback=progress)

    result = run(main)
    assert not result.is_error
    fit = result.structured_content
    assert fit["parameters"]["plant.K"] == pytest.approx(2.0, rel=1e-3)
    assert len(seen) == fit["simulations"] and "best loss" in seen[-1][1]
