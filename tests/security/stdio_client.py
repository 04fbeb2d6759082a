"""A raw JSON-RPC client for a `jaxonomy-mcp` subprocess over stdio, with deadlines and kill-by-PID.

The SDK's client hides the process and waits forever on a message the server never answers;
these tests need the opposite: every read has a deadline, unparseable bytes can be sent, and
the server is always stopped by its PID. Used by tests/security and bench/soak_first_calls.py.
"""

from __future__ import annotations

import json
import os
import pathlib
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROTOCOL = "2025-06-18"


def server_command(*extra: str) -> list[str]:
    script = shutil.which("jaxonomy-mcp", path=str(pathlib.Path(sys.executable).parent))
    return [script, *extra] if script else [sys.executable, "-m", "mcp_server", *extra]


class StdioServer:
    """One server process. `request(...)` sends a call and waits (bounded) for its answer."""

    def __init__(self, *extra: str, env: dict[str, str] | None = None, memory_limit_mb: float | None = None):
        full_env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", MPLBACKEND="Agg")
        full_env.update(env or {})
        command = server_command(*extra)
        if memory_limit_mb:  # the whole server (and its workers) under one address-space cap
            prlimit = shutil.which("prlimit")
            if prlimit is None:
                raise RuntimeError("prlimit (util-linux) is needed to cap the server's memory")
            command = [prlimit, f"--as={int(memory_limit_mb * 2**20)}", "--", *command]
        self._stderr = tempfile.TemporaryFile()  # a file, not a pipe: a chatty server never blocks on it
        self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._stderr, env=full_env, cwd=str(ROOT))
        self.pid = self.proc.pid
        self._buffer = b""
        self._next_id = 0
        self._selector = selectors.DefaultSelector()
        self._selector.register(self.proc.stdout, selectors.EVENT_READ)
        os.set_blocking(self.proc.stdout.fileno(), False)

    # -- wire ------------------------------------------------------------------
    def send_raw(self, data: bytes) -> None:
        self.proc.stdin.write(data)
        self.proc.stdin.flush()

    def send(self, message: dict) -> None:
        self.send_raw(json.dumps(message).encode() + b"\n")

    def read_message(self, timeout: float) -> dict | None:
        """The next JSON line from the server, or None at the deadline (or when it exited)."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not self._selector.select(left):
                if self.proc.poll() is not None:
                    return None
                if left <= 0:
                    return None
                continue
            chunk = self.proc.stdout.read(1 << 16)
            if not chunk:
                return None
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def wait_for(self, request_id: Any, timeout: float) -> dict | None:
        deadline = time.monotonic() + timeout
        while True:
            message = self.read_message(max(0.0, deadline - time.monotonic()))
            if message is None or message.get("id") == request_id:
                return message

    def request(self, method: str, params: dict | None = None, timeout: float = 60.0) -> dict | None:
        self._next_id += 1
        message = {"jsonrpc": "2.0", "id": self._next_id, "method": method}
        if params is not None:
            message["params"] = params
        self.send(message)
        return self.wait_for(self._next_id, timeout)

    def initialize(self, timeout: float = 120.0) -> dict | None:
        answer = self.request("initialize", {"protocolVersion": PROTOCOL, "capabilities": {},
                                             "clientInfo": {"name": "security-tests", "version": "1"}}, timeout)
        if answer is not None:
            self.send({"jsonrpc": "2.0", "method": "notifications/initialized"})
        return answer

    def call_tool(self, name: str, arguments: dict, timeout: float = 60.0) -> dict | None:
        return self.request("tools/call", {"name": name, "arguments": arguments}, timeout)

    # -- lifetime --------------------------------------------------------------
    def stderr_tail(self, chars: int = 4000) -> str:
        self._stderr.seek(0)
        return self._stderr.read().decode("utf-8", "replace")[-chars:]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def resident_mb(self) -> float:
        from mcp_server.execution import resident_mb

        return resident_mb(self.pid)

    def stop(self) -> None:
        """Close stdin, then kill by PID if it has not exited within a few seconds."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.kill(self.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
        self._selector.close()
        self.proc.stdout.close()

    def __enter__(self) -> "StdioServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.alive():
            self.stop()


def text_of(answer: dict) -> str:
    content = answer.get("result", {}).get("content") or [{}]
    return content[0].get("text", "")


def first_calls(server: StdioServer, timeout: float) -> dict[str, float]:
    """create_model, add_block(PID) and simulate, fired right after initialize. Returns each call's
    seconds; raises AssertionError naming the call that did not answer within `timeout`."""
    times: dict[str, float] = {}
    start = time.monotonic()
    assert server.initialize(timeout) is not None, "initialize got no answer"
    times["initialize"] = time.monotonic() - start
    steps = [
        ("create_model", {"name": "pid_loop"}),
        ("add_block", {"model_id": "m1", "block_type": "PID", "name": "pid",
                       "parameters": {"kp": 2.0, "ki": 1.0, "kd": 0.1, "n": 50.0}}),
        ("add_block", {"model_id": "m1", "block_type": "Step", "name": "ref", "parameters": {"step_time": 0.1}}),
        ("connect", {"model_id": "m1", "source": "ref.out_0", "target": "pid.in_0"}),
        ("simulate", {"model_id": "m1", "stop_time": 1.0, "plot": False}),
    ]
    for name, arguments in steps:
        t0 = time.monotonic()
        answer = server.call_tool(name, arguments, timeout)
        assert answer is not None, (f"{name} got no answer within {timeout:g} s (server alive: {server.alive()}); "
                                    f"stderr: {server.stderr_tail()}")
        result = answer.get("result", {})
        assert not result.get("isError"), f"{name} failed: {text_of(answer)}"
        times[name if name not in times else f"{name}2"] = time.monotonic() - t0
    assert server.request("ping", timeout=timeout) is not None, "ping got no answer"
    return times
