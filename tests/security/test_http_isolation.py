"""Streamable HTTP on 127.0.0.1: two token holders never see or touch each other's models.

A real `jaxonomy-mcp --transport streamable-http` with two tokens, driven with raw HTTP
(so every header is under the test's control), bounded in time and stopped by PID.
"""

from __future__ import annotations

import http.client
import json
import os
import signal
import socket
import subprocess
import tempfile
import time

import pytest

from stdio_client import ROOT, PROTOCOL, server_command

TOKENS = {"alice": "alice-token-0123456789abcdef", "bob": "bob-token-0123456789abcdef00"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HttpServer:
    """`jaxonomy-mcp --transport streamable-http --token-file ...` on a free loopback port."""

    def __init__(self, *extra: str, env: dict | None = None):
        self.port = _free_port()
        self.token_file = tempfile.NamedTemporaryFile("w", suffix=".tokens", delete=False)
        self.token_file.write("".join(f"{name} {token}\n" for name, token in TOKENS.items()))
        self.token_file.close()
        extra = ("--token-file", self.token_file.name, *extra)
        self.log = tempfile.TemporaryFile()
        full_env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", MPLBACKEND="Agg", **(env or {}))
        self.proc = subprocess.Popen(
            server_command("--transport", "streamable-http", "--port", str(self.port), *extra), env=full_env,
            cwd=str(ROOT), stdin=subprocess.DEVNULL, stdout=self.log, stderr=self.log)

    def wait_ready(self, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.tail()
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    return
            except OSError:
                time.sleep(0.5)
        raise AssertionError("the HTTP server did not start")

    def tail(self) -> str:
        self.log.seek(0)
        return self.log.read().decode("utf-8", "replace")[-3000:]

    def post(self, body: dict, token: str | None = None, session: str | None = None, host: str | None = None,
             origin: str | None = None) -> tuple[int, dict, dict | None]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=120)
        headers = {"Content-Type": "application/json", "Accept": "application/json, text/event-stream",
                   "MCP-Protocol-Version": PROTOCOL}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        if session:
            headers["Mcp-Session-Id"] = session
        if host:
            headers["Host"] = host
        if origin:
            headers["Origin"] = origin
        conn.request("POST", "/mcp", json.dumps(body), headers)
        response = conn.getresponse()
        raw = response.read().decode()
        conn.close()
        message = None
        for line in raw.splitlines():
            if line.startswith("data:") and line[5:].strip():
                message = json.loads(line[5:])
        if message is None and raw.strip().startswith("{"):
            message = json.loads(raw)
        return response.status, dict(response.getheaders()), message

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        os.unlink(self.token_file.name)


class Client:
    def __init__(self, server: HttpServer, token: str):
        self.server, self.token, self.session, self.next_id = server, token, None, 0

    def request(self, method: str, params: dict) -> dict:
        self.next_id += 1
        status, headers, message = self.server.post({"jsonrpc": "2.0", "id": self.next_id, "method": method,
                                                     "params": params}, self.token, self.session)
        assert status == 200, (status, message)
        lowered = {k.lower(): v for k, v in headers.items()}
        self.session = self.session or lowered.get("mcp-session-id")
        return message

    def open(self) -> "Client":
        self.request("initialize", {"protocolVersion": PROTOCOL, "capabilities": {},
                                    "clientInfo": {"name": "isolation", "version": "1"}})
        self.server.post({"jsonrpc": "2.0", "method": "notifications/initialized"}, self.token, self.session)
        return self

    def tool(self, name: str, arguments: dict) -> dict:
        return self.request("tools/call", {"name": name, "arguments": arguments})["result"]


@pytest.fixture(scope="module")
def server():
    srv = HttpServer()
    try:
        srv.wait_ready()
        yield srv
    finally:
        srv.stop()


def test_two_token_holders_are_isolated(server):
    alice = Client(server, TOKENS["alice"]).open()
    bob = Client(server, TOKENS["bob"]).open()
    made = alice.tool("create_model", {"name": "alices"})
    assert made["structuredContent"]["model_id"] == "m1"
    assert bob.tool("list_models", {})["structuredContent"]["models"] == []
    denied = bob.tool("add_block", {"model_id": "m1", "block_type": "Gain", "name": "g", "parameters": {}})
    assert denied["isError"] and "no model with model_id 'm1'" in denied["content"][0]["text"]
    # Bob presenting Alice's session id with his own token: the SDK answers as if it did not exist.
    status, _, _ = server.post({"jsonrpc": "2.0", "id": 9, "method": "tools/call",
                                "params": {"name": "list_models", "arguments": {}}}, TOKENS["bob"], alice.session)
    assert status == 404
    assert [m["name"] for m in alice.tool("list_models", {})["structuredContent"]["models"]] == ["alices"]


def test_requests_without_a_valid_token_or_with_a_foreign_host_are_refused(server):
    body = {"jsonrpc": "2.0", "id": 1, "method": "initialize",
            "params": {"protocolVersion": PROTOCOL, "capabilities": {}, "clientInfo": {"name": "x", "version": "1"}}}
    assert server.post(body)[0] == 401
    assert server.post(body, token="guessed-token-0123456789")[0] == 401
    assert server.post(body, TOKENS["alice"], host="evil.example")[0] in (400, 421)
    assert server.post(body, TOKENS["alice"], origin="http://evil.example")[0] in (400, 403)


def test_a_non_loopback_host_without_tokens_and_stateless_without_tokens_refuse_to_start():
    for extra in (("--host", "0.0.0.0"), ("--stateless",)):
        proc = subprocess.run(server_command("--transport", "streamable-http", "--port", str(_free_port()), *extra),
                              env=dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu"), cwd=str(ROOT),
                              capture_output=True, text=True, timeout=180)
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert "--token-file" in proc.stderr


def _resident_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _close(server: HttpServer, client: Client) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    conn.request("DELETE", "/mcp", headers={"Authorization": f"Bearer {client.token}",
                                            "Mcp-Session-Id": client.session, "MCP-Protocol-Version": PROTOCOL})
    status = conn.getresponse().status
    conn.close()
    return status


@pytest.mark.slow
def test_closed_sessions_free_their_runs(server):
    # Eight sessions (four per token) keep four runs each of two 1,000-value signals, then close: the
    # server's resident memory falls back (the review saw 338 -> 1072 MB kept for an hour).
    n = 1000
    spec = {"name": "wide", "stop_time": 10.0, "solver": {"max_step": 0.01},
            "blocks": [{"name": "c", "type": "Constant", "parameters": {"value": [1.0] * n}},
                       {"name": "x", "type": "Integrator", "parameters": {"initial_state": [0.0] * n}}],
            "connections": [{"source": "c.out_0", "target": "x.in_0"}]}
    before = _resident_mb(server.proc.pid)
    clients = [Client(server, TOKENS["alice" if k % 2 else "bob"]).open() for k in range(8)]
    for client in clients:
        mid = client.tool("import_model", {"spec": spec})["structuredContent"]["model_id"]
        for _ in range(4):
            result = client.tool("simulate", {"model_id": mid, "plot": False})
            assert not result.get("isError"), result
    held = _resident_mb(server.proc.pid)
    assert all(_close(server, client) in (200, 204) for client in clients)
    deadline = time.monotonic() + 30
    while _resident_mb(server.proc.pid) > before + 0.25 * (held - before) and time.monotonic() < deadline:
        time.sleep(0.5)  # the SDK tears each transport down in its own task
    after = _resident_mb(server.proc.pid)
    print(f"\nserver resident MB: before {before:.0f}, 8 sessions x 4 runs held {held:.0f}, after closing {after:.0f}")
    assert held - before > 200  # the runs were really kept (8 x 4 x 2 x 1,001 x 1,000 x 8 B = 512 MB)
    assert after - before < 0.25 * (held - before)
    status, _, _ = server.post({"jsonrpc": "2.0", "id": 5, "method": "tools/call",
                                "params": {"name": "list_models", "arguments": {}}}, TOKENS["alice"],
                               clients[1].session)
    assert status == 404  # the session is gone, not just emptied
