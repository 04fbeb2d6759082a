"""The session registry: models, compiled programs and runs, per client session.

The server's lifespan creates one `SessionRegistry`; it lives as long as the
connection (stdio, in-memory) or the server (streamable HTTP, where sessions
are told apart by their `mcp-session-id`). Everything is bounded by `Limits`:
models per session, blocks per model, stored runs and their memory, and
sessions idle longer than `idle_expiry_s` are dropped.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import threading
import time
from typing import Any, Callable

import anyio

from jaxonomy.models.spec import ModelSpec

from .errors import ToolError
from .limits import Limits

__all__ = ["ModelEntry", "RunRecord", "Session", "SessionRegistry"]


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
    """One client's models, compiled programs and runs."""

    def __init__(self, key: str, limits: Limits, clock: Callable[[], float]):
        self.key = key
        self.limits = limits
        self.clock = clock
        self.last_used = clock()
        self.models: dict[str, ModelEntry] = {}
        self.runs: collections.OrderedDict[str, RunRecord] = collections.OrderedDict()
        self.compiled: collections.OrderedDict[Any, Any] = collections.OrderedDict()
        self._compiled_lock = threading.Lock()  # worker threads read and fill the cache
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

    # -- compiled programs ------------------------------------------------------
    def compiled_get(self, key: Any) -> Any:
        with self._compiled_lock:
            value = self.compiled.get(key)
            if value is not None:
                self.compiled.move_to_end(key)
            return value

    def compiled_put(self, key: Any, value: Any) -> None:
        with self._compiled_lock:
            self.compiled[key] = value
            self.compiled.move_to_end(key)
            while len(self.compiled) > self.limits.max_compiled_per_session:
                self.compiled.popitem(last=False)


class SessionRegistry:
    """All sessions of one server lifespan, with idle expiry and a session cap."""

    def __init__(self, limits: Limits, clock: Callable[[], float] = time.monotonic):
        self.limits = limits
        self.clock = clock
        self.sessions: dict[str, Session] = {}

    def expire_idle(self) -> list[str]:
        now = self.clock()
        gone = [k for k, s in self.sessions.items() if now - s.last_used > self.limits.idle_expiry_s]
        for key in gone:
            del self.sessions[key]
        return gone

    def get(self, key: str) -> Session:
        self.expire_idle()
        session = self.sessions.get(key)
        if session is None:
            if len(self.sessions) >= self.limits.max_sessions:
                oldest = min(self.sessions.values(), key=lambda s: s.last_used)
                del self.sessions[oldest.key]
            session = Session(key, self.limits, self.clock)
            self.sessions[key] = session
        session.last_used = self.clock()
        return session
