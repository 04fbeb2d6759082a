"""The Jaxonomy MCP server: `build_server()` returns an `MCPServer` with every tool registered.

```python
from mcp import Client
async with Client(build_server()) as client:
    await client.call_tool("list_blocks", {"category": "sources"})
```
"""

from __future__ import annotations

import contextlib
import functools
import logging
import time
from typing import AsyncIterator

from mcp.server import MCPServer
from mcp.server.mcpserver.exceptions import UnexpectedToolError

from .limits import Limits
from .errors import ToolError, describe_unexpected
from .execution import Workers, allocation_budget, call_time_error, watchdog
from .files import FilePolicy, installed
from . import guides
from .sessions import SessionRegistry
from .values import check_arguments
from .tools import arguments, catalog, fit, linearize, models, simulate, sweep, uq
from .tools._common import AppState

__all__ = ["build_server", "enable_compile_cache", "warm_up", "JaxonomyServer", "INSTRUCTIONS"]

log = logging.getLogger("jaxonomy.mcp")

INSTRUCTIONS = """\
Jaxonomy simulates hybrid dynamical systems (block diagrams: continuous ODEs, periodic discrete updates,
zero-crossing events) on JAX, with exact gradients.
Typical session: list_blocks / describe_block -> create_model -> add_block (answers with port names) ->
connect('block.port', 'block.port') -> validate_model -> simulate (summaries + small plot; get_signal for
samples). Then fit_parameters (exact gradients), linearize (A, B, C, D, poles), sweep (one batched run).
Custom equations: ExpressionODE / Expression blocks with formula strings (no Python code).
Errors say what to change in their first line; a failed call leaves the model as it was.
Resources: jaxonomy://skill (how to use the tools), jaxonomy://blocks/{block_type}, jaxonomy://answers/{tool}
(answer schemas); prompts: the six canonical tasks.
"""


@functools.cache
def warm_up() -> float:
    """Load what the first simulation needs (XLA backend, plotting, SciPy) once per process, in the
    lifespan, before the server accepts its first request; returns the seconds it took.

    It used to run in a background thread while tools were already being called: a C extension
    loading in that thread while a worker initialised XLA deadlocked the server on its first
    calls. Measured on this machine (bench/soak_first_calls.py): it takes 1.0-1.5 s, all of it
    taken off the first simulate, so it is kept, but serialised before any request.
    """
    start = time.perf_counter()
    try:
        import jax
        import jax.numpy as jnp
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
        from matplotlib.figure import Figure  # noqa: F401
        import scipy.signal  # noqa: F401

        jax.jit(lambda x: jnp.sin(x) + 1.0)(jnp.float64(0.0)).block_until_ready()
    except Exception:  # noqa: BLE001 - warming up is only an optimisation
        log.debug("warm-up failed", exc_info=True)
    return time.perf_counter() - start


class JaxonomyServer(MCPServer):
    """`MCPServer` whose every tool call runs under the watchdog (`limits.max_call_time_s`): a call
    that waits on a lock or a thread that never returns answers with an error, and the event loop
    keeps serving other calls and pings meanwhile."""

    def __init__(self, *args, limits: Limits, **kwargs):
        super().__init__(*args, **kwargs)
        self.limits = limits

    files: FilePolicy = FilePolicy()  # what blocks may read (mcp_server/files.py)

    async def call_tool(self, name, arguments, context=None):
        try:
            check_arguments(name, arguments)  # valid Unicode, 64-bit integers (mcp_server/values.py)
            budgets = allocation_budget(self.limits.element_budget, self.limits.max_compile_memory_mb)
            with watchdog(self.limits, name), installed(self.files), budgets:
                return await super().call_tool(name, arguments, context)
        except TimeoutError:
            raise call_time_error(self.limits, name) from None
        except UnexpectedToolError as exc:
            # The SDK would answer a bare "Error executing tool NAME"; say what went wrong instead.
            log.exception("tool %s crashed", name)
            raise ToolError(describe_unexpected(exc.__cause__ or exc, name)) from exc


def enable_compile_cache(path: str) -> None:
    """Keep XLA executables in `path` across server restarts (JAX's persistent compilation cache): a model
    compiled once starts in a fraction of the time in the next session."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    compilation_cache.set_cache_dir(path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def build_server(limits: Limits | None = None, start_workers: bool = False,
                 data_dirs: tuple[str, ...] | list[str] = (), tokens: dict[str, str] | None = None,
                 server_url: str = "http://127.0.0.1:8000/mcp", stateless: bool = False) -> MCPServer:
    """A new server. One worker pool (`limits.worker_threads` threads, `limits.worker_processes`
    processes) is shared by all its sessions; `start_workers` starts the processes in the lifespan
    (the command line does; tests start them on first use). Blocks read files only from `data_dirs`
    and `JAXONOMY_MCP_DATA_DIRS` (none by default; see mcp_server/files.py). With `tokens`
    ({token: principal}) every HTTP request needs `Authorization: Bearer TOKEN` and models belong
    to the token's principal (`server_url` is the resource the tokens are for); `stateless` keys
    sessions by principal alone (see mcp_server/sessions.py)."""
    limits = limits or Limits.from_env()
    files = FilePolicy.from_env(data_dirs, max_bytes=int(limits.max_data_file_mb * 2**20),
                                timeout_s=limits.data_read_timeout_s)

    @contextlib.asynccontextmanager
    async def lifespan(_server: MCPServer) -> AsyncIterator[AppState]:
        from jaxonomy.library.catalog import catalog as load_catalog

        workers = Workers(limits, files)
        load_catalog()  # import every block once, before the first request
        warm_up()  # before the first request, never beside one
        try:
            if start_workers:
                import anyio

                await anyio.to_thread.run_sync(workers.processes.start)
            yield AppState(SessionRegistry(limits, stateless=stateless), workers, limits)
        finally:
            workers.close()  # worker processes end with the server, stopped by PID

    from jaxonomy import __version__

    auth_kwargs = {}
    if tokens:
        from mcp.server.auth.settings import AuthSettings

        from .auth import StaticTokenVerifier

        auth_kwargs = dict(token_verifier=StaticTokenVerifier(tokens),
                           auth=AuthSettings(issuer_url=server_url, resource_server_url=server_url))
    server = JaxonomyServer("jaxonomy", title="Jaxonomy", instructions=INSTRUCTIONS, version=__version__,
                            lifespan=lifespan, log_level="WARNING", limits=limits, **auth_kwargs)
    server.files = files
    for module in (catalog, models, simulate, fit, linearize, sweep, uq, arguments):  # arguments: last
        module.register(server)
    guides.register(server)  # resources and prompts
    return server
