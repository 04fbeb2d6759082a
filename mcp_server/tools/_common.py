"""What every tool module shares: the app state, sessions, answers, annotations."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from mcp.server.mcpserver import Context, Image
from mcp.types import CallToolResult, TextContent, ToolAnnotations
from pydantic import BaseModel

from ..errors import ToolError, translate_errors
from ..limits import Limits
from ..execution import Workers, run_light
from ..sessions import Session, SessionRegistry, session_for

__all__ = ["AppState", "session_of", "app_of", "answer", "light", "heavy", "spec_data", "simulate_request",
           "READ_ONLY", "ADDITIVE", "ADDITIVE_IDEMPOTENT", "DESTRUCTIVE_IDEMPOTENT", "DESTRUCTIVE", "ToolError"]


@dataclasses.dataclass
class AppState:
    registry: SessionRegistry
    workers: Workers
    limits: Limits
    warm_up: Callable[[], None] = lambda: None  # no-op: server.warm_up runs in the lifespan, before any request


def app_of(ctx: Context) -> AppState:
    return ctx.request_context.lifespan_context


def session_of(ctx: Context) -> Session:
    """This client's session: its authenticated principal's, for this MCP connection (never a key the client
    sends; see mcp_server/sessions.py)."""
    return session_for(ctx)


def answer(result: BaseModel, *images: bytes) -> CallToolResult:
    """A structured answer (compact JSON text plus `structured_content`) and optional PNG images."""
    data = result.model_dump(mode="json", exclude_none=True)
    content: list[Any] = [TextContent(type="text", text=result.model_dump_json(exclude_none=True))]
    content += [Image(data=png, format="png").to_image_content() for png in images if png]
    return CallToolResult(content=content, structured_content=data)


async def light(fn: Callable[..., Any], *args: Any, ctx: Context | None = None, what: str = "call") -> Any:
    """Quick Python work (building blocks) in a thread, so the event loop never waits on it; under
    `limits.max_light_time_s` (a thread that hangs is abandoned, see mcp_server/execution.py)."""
    limit = app_of(ctx).limits.max_light_time_s if ctx is not None else Limits().max_light_time_s
    return await run_light(limit, fn, *args, what=what)


async def heavy(ctx: Context, fn: Callable[..., Any], *args: Any, what: str = "simulation",
                affinity: str | None = None) -> Any:
    """Compile/simulate/fit work under the wall-time limit: in the worker process (killed on time-out)
    for plain-data functions of `mcp_server.operations`, else in the bounded thread pool."""
    with translate_errors():
        return await app_of(ctx).workers.run(fn, *args, what=what, affinity=affinity)


def spec_data(spec) -> dict:
    """The spec as plain data for the operations (mcp_server/operations.py)."""
    return spec.model_dump(mode="json")


def simulate_request(limits: Limits, request: dict) -> dict:
    """`request` with the session's limits that the operations enforce."""
    return {"max_steps": limits.max_steps, "wall_time_s": limits.max_wall_time_s, "max_signals": limits.max_signals,
            "max_stop_time": limits.max_stop_time, "max_compiled": limits.max_compiled_per_session, **request}


READ_ONLY = ToolAnnotations(read_only_hint=True, open_world_hint=False)
ADDITIVE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False,
                           open_world_hint=False)
ADDITIVE_IDEMPOTENT = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=True,
                                      open_world_hint=False)
DESTRUCTIVE_IDEMPOTENT = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=True,
                                         open_world_hint=False)
DESTRUCTIVE = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=False,
                              open_world_hint=False)
