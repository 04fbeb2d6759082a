"""Server limits: what one session, model or call may use.

Every limit has a clear error naming it and what to do. Values can be
changed with environment variables `JAXONOMY_MCP_<NAME>` (for example
`JAXONOMY_MCP_MAX_WALL_TIME_S=120`).
"""

from __future__ import annotations

import dataclasses
import os

__all__ = ["Limits"]


@dataclasses.dataclass(frozen=True)
class Limits:
    max_sessions: int = 32
    max_sessions_per_principal: int = 8  # a principal over it loses its own oldest session, nobody else's
    max_models_per_session: int = 32
    max_blocks_per_model: int = 200
    max_runs_per_session: int = 16
    max_memory_mb_per_session: float = 256.0
    max_compiled_per_session: int = 16  # model structures (compiled programs) a worker process keeps, LRU
    idle_expiry_s: float = 3600.0
    max_stop_time: float = 1e6
    max_steps: int = 200_000
    max_signals: int = 24
    max_points: int = 2_000
    max_data_points: int = 5_000
    max_sweep_values: int = 64
    max_uq_runs: int = 8192  # simulations in one uncertainty / sensitivity call
    max_fit_iterations: int = 500
    max_fit_parameters: int = 16
    max_spec_bytes: int = 1_000_000
    max_request_bytes: int = 8_000_000  # one message on the transport (stdio line, HTTP body)
    max_data_file_mb: float = 16.0  # one data file a block reads (only from the data directories)
    data_read_timeout_s: float = 10.0
    max_wall_time_s: float = 120.0
    max_light_time_s: float = 30.0  # quick work: building a block, exporting, validating
    max_call_time_s: float = 300.0  # a whole tool call, waiting for locks included (0: no limit)
    worker_threads: int = 2
    # Persistent processes for heavy operations (killed on time-out, crash-isolated); 0 runs them in
    # threads of this process (embedding, in-memory tests). The command line defaults to 1.
    worker_processes: int = 0
    max_worker_memory_mb: float = 3072.0  # resident memory of one worker process
    # estimated memory XLA may use to compile one simulation program (mcp_server/budgets.py), refused above
    max_compile_memory_mb: float = 2048.0
    worker_preload: bool = True  # a new worker imports JAX and the block library before its first call

    @property
    def element_budget(self) -> int:
        """float64 elements one block may allocate: the session's memory budget."""
        return int(self.max_memory_mb_per_session * 2**20 / 8)

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> "Limits":
        environ = os.environ if environ is None else environ
        values = {}
        for field in dataclasses.fields(cls):
            raw = environ.get(f"JAXONOMY_MCP_{field.name.upper()}")
            if raw is not None:
                values[field.name] = type(field.default)(float(raw))
        return cls(**values)
