"""The session registry: models, compiled programs and runs, per client session.

The server's lifespan creates one `SessionRegistry`; it lives as long as the
connection (stdio, in-memory) or the server (streamable HTTP). Sessions belong
to an authenticated principal (see `SessionRegistry`). Everything is bounded by `Limits`:
models per session, blocks per model, stored runs and their memory, and
sessions idle longer than `idle_expiry_s` are dropped.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import time
import weakref
from typing import Any, Callable

import anyio

from jaxonomy.models.spec import ModelSpec

from .errors import ToolError
from .limits import Limits

__all__ = ["ModelEntry", "RunRecord", "Session", "SessionRegistry", "session_for", "principal_of_request"]


@dataclasses.dataclass
class ModelEntry:
    model_id: str
    spec: ModelSpec
    lock: anyio.Lock = dataclasses.field(default_factory=anyio.Lock)
    version: int = 0

    def replace(self, spec: ModelSpec) -> None:
        self.spec = spec
        self.version += 1


@dataclasses.dataclass
class RunRecord:
    run_id: str
    model_id: str
    time: Any  # np.ndarray (T,)
    outputs: dict  # name -> np.ndarray (T, ...)
    nbytes: int


class Session:
    """One client's models and runs (compiled programs are kept by `mcp_server.operations`, per process, by
    structure)."""

    def __init__(self, key: str, limits: Limits, clock: Callable[[], float]):
        self.key = key
        self.limits = limits
        self.clock = clock
        self.last_used = clock()
        self.models: dict[str, ModelEntry] = {}
        self.runs: collections.OrderedDict[str, RunRecord] = collections.OrderedDict()
        self._ids: dict[str, itertools.count] = {}

    # -- models ---------------------------------------------------------------
    def new_id(self, prefix: str) -> str:
        counter = self._ids.setdefault(prefix, itertools.count(1))
        return f"{prefix}{next(counter)}"

    def add_model(self, spec: ModelSpec) -> ModelEntry:
        if len(self.models) >= self.limits.max_models_per_session:
            raise ToolError(f"this session already holds {self.limits.max_models_per_session} models, the limit; "
                            "delete_model one you no longer need")
        if spec.count_blocks() > self.limits.max_blocks_per_model:
            raise ToolError(f"the model has {spec.count_blocks()} blocks; the limit is "
                            f"{self.limits.max_blocks_per_model}. Split it into smaller models")
        entry = ModelEntry(self.new_id("m"), spec)
        self.models[entry.model_id] = entry
        return entry

    def model(self, model_id: str) -> ModelEntry:
        entry = self.models.get(model_id)
        if entry is None:
            known = ", ".join(f"{k} ({e.spec.name})" for k, e in self.models.items()) or "none"
            raise ToolError(f"no model with model_id '{model_id}'; create_model makes one (sessions idle for "
                            f"{self.limits.idle_expiry_s:g} s are cleared). Models in this session: {known}")
        return entry

    def delete_model(self, model_id: str) -> ModelEntry:
        entry = self.model(model_id)
        del self.models[model_id]
        for run_id in [r for r, rec in self.runs.items() if rec.model_id == model_id]:
            del self.runs[run_id]
        return entry

    # -- runs -----------------------------------------------------------------
    @property
    def run_bytes(self) -> int:
        return sum(r.nbytes for r in self.runs.values())

    def add_run(self, model_id: str, time_: Any, outputs: dict) -> RunRecord:
        nbytes = int(time_.nbytes + sum(v.nbytes for v in outputs.values()))
        budget = int(self.limits.max_memory_mb_per_session * 2**20)
        if nbytes > budget:
            raise ToolError(f"the run recorded {nbytes / 2**20:.1f} MB, above this session's "
                            f"{self.limits.max_memory_mb_per_session:g} MB; record fewer signals or a shorter "
                            "stop_time")
        record = RunRecord(self.new_id("r"), model_id, time_, outputs, nbytes)
        self.runs[record.run_id] = record
        while len(self.runs) > self.limits.max_runs_per_session or self.run_bytes > budget:
            self.runs.popitem(last=False)  # the oldest run goes first
        return record

    def run(self, run_id: str) -> RunRecord:
        record = self.runs.get(run_id)
        if record is None:
            kept = ", ".join(self.runs) or "none"
            raise ToolError(f"no run with run_id '{run_id}' (runs kept: {kept}; the oldest are dropped after "
                            f"{self.limits.max_runs_per_session}); simulate again for a new run_id")
        return record


class SessionRegistry:
    """All sessions of one server lifespan, with idle expiry and per-principal limits.

    A session belongs to a *principal*: the client id of the bearer token that authenticated the
    request (HTTP with tokens), else `"local"` (stdio, in-memory, loopback HTTP without tokens).
    Within a principal, an HTTP session is the SDK's session: its id is issued by the SDK, which
    answers 404 to an id it did not issue or one presented with another token, so a client cannot
    invent or borrow one. Its connection object is held weakly, so a closed session's models and
    runs are freed with it. stdio and in-memory servers run one lifespan per connection. A principal at its session limit loses its own least recently used session; a full
    server refuses a new principal instead of evicting somebody else's models. In stateless HTTP
    mode (`stateless=True`) each principal has one session for all its requests.
    """

    def __init__(self, limits: Limits, clock: Callable[[], float] = time.monotonic, stateless: bool = False):
        self.limits = limits
        self.clock = clock
        self.stateless = stateless
        self.sessions: dict[Any, Session] = {}
        self._owners: dict[Any, str] = {}
        self._by_connection: "weakref.WeakKeyDictionary[Any, Any]" = weakref.WeakKeyDictionary()
        self._serial = itertools.count(1)

    def expire_idle(self) -> list[Any]:
        now = self.clock()
        gone = [k for k, s in self.sessions.items() if now - s.last_used > self.limits.idle_expiry_s]
        for key in gone:
            self._drop(key)
        return gone

    def _drop(self, key: Any) -> None:
        self.sessions.pop(key, None)
        self._owners.pop(key, None)

    def principal_sessions(self, principal: str) -> list[Session]:
        return [s for k, s in self.sessions.items() if self._owners.get(k) == principal]

    def get(self, key: Any, principal: str = "local") -> Session:
        """The session `key` of `principal`, created when new (within the limits above)."""
        self.expire_idle()
        session = self.sessions.get(key)
        if session is not None and self._owners.get(key) != principal:
            raise ToolError("this session belongs to another client; open your own session")
        if session is None:
            mine = self.principal_sessions(principal)
            per_principal = min(self.limits.max_sessions_per_principal, self.limits.max_sessions)
            if len(mine) >= per_principal or (len(self.sessions) >= self.limits.max_sessions and mine):
                oldest = min(mine, key=lambda s: s.last_used)
                self._drop(oldest.key)
            elif len(self.sessions) >= self.limits.max_sessions:
                raise ToolError(f"the server holds its limit of {self.limits.max_sessions} sessions; try again "
                                "later (sessions idle for "
                                f"{self.limits.idle_expiry_s:g} s are cleared)")
            session = Session(key, self.limits, self.clock)
            self.sessions[key] = session
            self._owners[key] = principal
        session.last_used = self.clock()
        return session

    def for_connection(self, connection: Any, principal: str, session_id: str | None = None) -> Session:
        """The session of one client connection.

        `session_id` is the SDK-issued HTTP session id (validated by the SDK, and bound to the token
        that opened it); without one (stdio, in-memory: one connection per server lifespan) the
        principal has one session. `connection`, when given, is held weakly: when the SDK drops it
        (the session closed) the session's models and runs are freed."""
        if self.stateless or session_id is None:
            key: Any = ("principal", principal)
        else:
            key = ("http", principal, session_id)
        session = self.get(key, principal)
        if connection is not None and key[0] == "http":
            try:
                if connection not in self._by_connection:
                    self._by_connection[connection] = key
                    stack = getattr(connection, "exit_stack", None)
                    if stack is not None:  # the SDK unwinds it when the connection closes (DELETE, idle, crash)
                        stack.callback(self._drop, key)
                    weakref.finalize(connection, self._drop, key)  # and whenever it is collected
            except TypeError:  # an object that cannot be weakly referenced: idle expiry frees it
                pass
        return session


def principal_of_request() -> str:
    """The authenticated principal of the current request: its token's client id, else "local"."""
    try:
        from mcp.server.auth.middleware.auth_context import get_access_token
    except ImportError:  # pragma: no cover - an SDK without the auth module
        return "local"
    token = get_access_token()
    return f"token:{token.client_id}" if token is not None else "local"


def session_for(ctx: Any) -> Session:
    """This request's session: the caller's principal and its MCP connection (see SessionRegistry)."""
    registry: SessionRegistry = ctx.request_context.lifespan_context.registry
    try:
        session = ctx.request_context.session
    except Exception:  # noqa: BLE001 - a context without a session object
        session = None
    # The SDK makes a ServerSession per request; on stateful HTTP the connection it serves lives as long
    # as the client's MCP session.
    connection = getattr(session, "connection", None) or getattr(session, "_connection", None)
    try:
        headers = ctx.headers or {}
    except Exception:  # noqa: BLE001 - no HTTP request (stdio, in-memory)
        headers = {}
    return registry.for_connection(connection, principal_of_request(), headers.get("mcp-session-id"))
