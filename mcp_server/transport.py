"""The stdio transport with an answer for every line: size cap and JSON pre-validation.

The SDK's stdio reader hands a line it cannot parse to the session as an exception, and the
client never hears back (JSON nested deeper than about 200 levels, a lone surrogate escape);
a 200 MB line is read whole into memory. `run_stdio(server, max_request_bytes)` reads stdin
itself, in bounded chunks, and before a line reaches the SDK:

- a line longer than `max_request_bytes` is dropped as it streams in (memory stays bounded)
  and answered with an Invalid Request error;
- a line that is not UTF-8 or not JSON, or nested deeper than `MAX_DEPTH`, gets a Parse error;
- a string holding a lone surrogate (which cannot be written back as UTF-8) gets an Invalid
  Request error carrying the request's id.
Everything else goes to the SDK unchanged.
"""

from __future__ import annotations

import json
import logging
import re
import sys
from typing import Any, AsyncIterator

import anyio
import mcp_types as types
from mcp.server.stdio import stdio_server
from mcp.shared.message import SessionMessage

__all__ = ["run_stdio", "check_message", "MAX_DEPTH", "LineError"]

log = logging.getLogger("jaxonomy.mcp")

MAX_DEPTH = 64
_ID = re.compile(rb'"id"\s*:\s*(-?\d{1,18}|"[^"\\]{0,200}")')
_CHUNK = 1 << 16


class LineError(Exception):
    def __init__(self, code: int, message: str, request_id: Any = None):
        super().__init__(message)
        self.code, self.message, self.request_id = code, message, request_id


def _request_id(data: Any) -> Any:
    rid = data.get("id") if isinstance(data, dict) else None
    return rid if isinstance(rid, (int, str)) and not isinstance(rid, bool) else None


def check_message(line: bytes) -> None:
    """Raise `LineError` for a line the SDK could not parse or answer; return for a good one."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LineError(types.PARSE_ERROR, f"Parse error: the message is not UTF-8 ({exc.reason} at byte "
                                           f"{exc.start})") from None
    try:
        data = json.loads(text)
    except RecursionError:
        raise LineError(types.PARSE_ERROR, f"Parse error: JSON nested too deeply (the limit is {MAX_DEPTH} "
                                           "levels)") from None
    except ValueError as exc:
        raise LineError(types.PARSE_ERROR, f"Parse error: {exc}") from None
    rid = _request_id(data)
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise LineError(types.PARSE_ERROR, f"Parse error: JSON nested deeper than {MAX_DEPTH} levels", rid)
        if isinstance(value, str):
            _check_text(value, rid)
        elif isinstance(value, dict):
            for key, item in value.items():
                _check_text(key, rid)
                stack.append((item, depth + 1))
        elif isinstance(value, list):
            stack.extend((item, depth + 1) for item in value)


def _check_text(value: str, rid: Any) -> None:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise LineError(types.INVALID_REQUEST, f"Invalid request: a string holds a lone surrogate "
                                               f"({value[exc.start:exc.end]!r} at position {exc.start}); send "
                                               "valid Unicode text", rid) from None


class _BoundedLines:
    """stdin as an async iterator of checked text lines; bad lines are answered, not passed on."""

    def __init__(self, stream: Any, max_bytes: int):
        self.stream = anyio.wrap_file(stream)
        self.max_bytes = max_bytes
        self.write_stream: Any = None
        self.ready = anyio.Event()

    async def _answer(self, error: LineError) -> None:
        await self.ready.wait()
        message = types.JSONRPCError(jsonrpc="2.0", id=error.request_id,
                                     error=types.ErrorData(code=error.code, message=error.message))
        log.info("answered an unusable message: %s", error.message)
        await self.write_stream.send(SessionMessage(message))

    async def _lines(self) -> AsyncIterator[bytes | LineError]:
        buffer = bytearray()
        dropping = False
        head = b""  # the start of a dropped line, where a request's id usually is
        while True:
            chunk = await self.stream.read1(_CHUNK)
            if not chunk:
                if buffer and not dropping:
                    yield bytes(buffer)
                return
            start = 0
            while True:
                end = chunk.find(b"\n", start)
                piece = chunk[start:] if end < 0 else chunk[start:end]
                if not dropping:
                    buffer += piece
                    if len(buffer) > self.max_bytes:
                        dropping, head = True, bytes(buffer[:4096])
                        buffer = bytearray()
                if end < 0:
                    break
                if dropping:
                    found = _ID.search(head)
                    rid = json.loads(found.group(1)) if found else None
                    yield LineError(types.INVALID_REQUEST, f"Invalid request: the message is longer than the "
                                                           f"server's limit of {self.max_bytes} bytes "
                                                           "(JAXONOMY_MCP_MAX_REQUEST_BYTES); send less data per "
                                                           "call", rid)
                elif buffer.strip():
                    yield bytes(buffer)
                buffer, dropping = bytearray(), False
                start = end + 1

    def __aiter__(self) -> AsyncIterator[str]:
        return self._checked()

    async def _checked(self) -> AsyncIterator[str]:
        async for item in self._lines():
            if isinstance(item, LineError):
                await self._answer(item)
                continue
            try:
                check_message(item)
            except LineError as error:
                await self._answer(error)
                continue
            yield item.decode("utf-8")


async def run_stdio(server: Any, max_request_bytes: int) -> None:
    """Serve `server` (an MCPServer) over stdin/stdout with every line answered."""
    lines = _BoundedLines(sys.stdin.buffer, max_request_bytes)
    low = server._lowlevel_server
    async with stdio_server(stdin=lines) as (read_stream, write_stream):
        lines.write_stream = write_stream
        lines.ready.set()
        await low.run(read_stream, write_stream, low.create_initialization_options())
