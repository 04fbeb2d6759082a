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
import os
import threading
import time
from typing import AsyncIterator

import anyio

from .limits import Limits, apply_xla_flags, compile_cache_dir, prune_compile_cache

# The server's XLA flags (mcp_server/limits.py) for this process, before anything below starts JAX's
# backend (XLA reads its flags once); when JAX runs already (embedded, tests) only the workers get them.
apply_xla_flags()

from mcp.server import MCPServer  # noqa: E402
from mcp.server.mcpserver.exceptions import UnexpectedToolError  # noqa: E402

from .errors import ToolError, describe_unexpected  # noqa: E402
from .execution import Workers, allocation_budget, call_time_error, watchdog  # noqa: E402
from .files import FilePolicy, installed  # noqa: E402
from . import guides  # noqa: E402
from .sessions import SessionRegistry  # noqa: E402
from .values import check_arguments  # noqa: E402
from .tools import arguments, catalog, fit, linearize, models, simulate, sweep, uq  # noqa: E402
from .tools._common import AppState  # noqa: E402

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


# Tools that only read the block catalog (pure Python, loaded before the first request): they may answer
# while the warm-up runs. Every other tool call waits for it (`JaxonomyServer.call_tool`).
CATALOG_TOOLS = frozenset({"list_blocks", "describe_block"})
WARM_UP_WAIT_S = 120.0


@functools.cache
def warm_up() -> float:
    """Load what the first simulation needs (XLA backend, plotting, SciPy) once per process; returns
    the seconds it took.

    It runs in a thread started in the lifespan, and no tool call that may touch JAX or load a C
    extension runs beside it: such calls wait for it to finish (`JaxonomyServer.call_tool`; only
    `CATALOG_TOOLS` do not). An earlier version let tool calls run beside it, and a C extension
    loading in this thread while a tool call initialised XLA deadlocked the server on its first
    calls. Measured on this machine (bench/soak_first_calls.py): it takes 0.9-1.5 s, all of it
    taken off the first simulate; running it beside the protocol handshake keeps it off the
    time to the first answer too.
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


def _warm_then_set(done: threading.Event) -> None:
    try:
        warm_up()
    finally:
        done.set()


class JaxonomyServer(MCPServer):
    """`MCPServer` whose every tool call runs under the watchdog (`limits.max_call_time_s`): a call
    that waits on a lock or a thread that never returns answers with an error, and the event loop
    keeps serving other calls and pings meanwhile."""

    def __init__(self, *args, limits: Limits, **kwargs):
        super().__init__(*args, **kwargs)
        self.limits = limits
        self.workers: Workers | None = None  # while the server runs (its lifespan)
        self.warmed = threading.Event()  # set when `warm_up` has finished (started in the lifespan)
        self.warmed.set()  # until a lifespan starts one

    async def _wait_for_warm_up(self) -> None:
        """Until the lifespan's warm-up thread is done. Not counted in the call's time limit (a short
        limit would fail calls on a loaded machine), but bounded: a warm-up stuck past
        `WARM_UP_WAIT_S` is logged and no longer waited for (a stuck thread loads nothing more)."""
        if self.warmed.is_set():
            return
        with anyio.move_on_after(WARM_UP_WAIT_S):
            while not self.warmed.is_set():
                await anyio.sleep(0.005)
        if not self.warmed.is_set():
            log.warning("the warm-up thread has not finished after %g s; tool calls no longer wait for it",
                        WARM_UP_WAIT_S)
            self.warmed.set()

    files: FilePolicy = FilePolicy()  # what blocks may read (mcp_server/files.py)

    async def call_tool(self, name, arguments, context=None):
        try:
            check_arguments(name, arguments)  # valid Unicode, 64-bit integers (mcp_server/values.py)
            budgets = allocation_budget(self.limits.element_budget, self.limits.max_compile_memory_mb)
            if name not in CATALOG_TOOLS:
                await self._wait_for_warm_up()  # never beside the warm-up: see `warm_up`
            with watchdog(self.limits, name), installed(self.files), budgets:
                return await super().call_tool(name, arguments, context)
        except TimeoutError:
            raise call_time_error(self.limits, name) from None
        except UnexpectedToolError as exc:
            # The SDK would answer a bare "Error executing tool NAME"; say what went wrong instead.
            log.exception("tool %s crashed", name)
            raise ToolError(describe_unexpected(exc.__cause__ or exc, name)) from exc


def enable_compile_cache(path: str, max_mb: float | None = None) -> None:
    """Keep XLA executables in `path` across server restarts (JAX's persistent compilation cache): a model
    compiled once starts in a fraction of the time in the next session. Entries are keyed by the program,
    the XLA flags and the JAX version, so a stale entry is never used; with `max_mb` the folder is first
    pruned to 3/4 of it when it holds more (least recently used files first). "off", "0" or "" (as
    $JAXONOMY_MCP_COMPILE_CACHE takes them) enable nothing."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if compile_cache_dir({"JAXONOMY_MCP_COMPILE_CACHE": path}) is None:
        return
    os.makedirs(path, mode=0o700, exist_ok=True)  # trusted content: the user's own folder
    if max_mb is not None:
        removed = prune_compile_cache(path, max_mb)
        if removed:
            log.info("compilation cache %s: %d least recently used files removed (limit %g MB)", path, removed,
                     max_mb)
    compilation_cache.set_cache_dir(path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def _compile_cache(choice: str | bool | None, start_workers: bool, limits: Limits) -> str | None:
    """The cache folder this server uses (enabled here), or None."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if choice == "auto":
        if current:  # enabled already (the command line's --compile-cache, a test's fixture)
            if start_workers:
                prune_compile_cache(current, limits.compile_cache_mb)
            return current
        choice = start_workers  # a server that runs its own workers: the command line
    if choice is True:
        choice = compile_cache_dir()
    elif isinstance(choice, str):
        choice = compile_cache_dir({"JAXONOMY_MCP_COMPILE_CACHE": choice})  # "off" and the like: None
    if not choice:
        return None
    if choice != current:
        enable_compile_cache(str(choice), limits.compile_cache_mb)
    return str(choice)


def build_server(limits: Limits | None = None, start_workers: bool = False,
                 data_dirs: tuple[str, ...] | list[str] = (), tokens: dict[str, str] | None = None,
                 server_url: str = "http://127.0.0.1:8000/mcp", stateless: bool = False,
                 compile_cache: str | bool | None = "auto") -> MCPServer:
    """A new server. One worker pool (`limits.worker_threads` threads, `limits.worker_processes`
    processes) is shared by all its sessions; `start_workers` starts the processes in the lifespan
    (the command line does; tests start them on first use), beside the server's own start-up, and
    the first call that needs one waits for it. Blocks read files only from `data_dirs`
    and `JAXONOMY_MCP_DATA_DIRS` (none by default; see mcp_server/files.py). With `tokens`
    ({token: principal}) every HTTP request needs `Authorization: Bearer TOKEN` and models belong
    to the token's principal (`server_url` is the resource the tokens are for); `stateless` keys
    sessions by principal alone (see mcp_server/sessions.py). `compile_cache`: a folder for JAX's
    persistent compilation cache, True for the per-user default (`mcp_server.limits.compile_cache_dir`:
    $JAXONOMY_MCP_COMPILE_CACHE, else ~/.cache/jaxonomy/xla; "off" there turns it off), False or None for
    none; "auto" keeps a cache enabled already and otherwise uses the default when `start_workers` (the
    command line) and none for an embedded server."""
    limits = limits or Limits.from_env()
    cache = _compile_cache(compile_cache, start_workers, limits)
    files = FilePolicy.from_env(data_dirs, max_bytes=int(limits.max_data_file_mb * 2**20),
                                timeout_s=limits.data_read_timeout_s)

    @contextlib.asynccontextmanager
    async def lifespan(_server: MCPServer) -> AsyncIterator[AppState]:
        from jaxonomy.library.catalog import catalog as load_catalog

        workers = server.workers = Workers(limits, files, compile_cache=cache)
        try:
            if start_workers:  # the worker processes start up beside this one; the first heavy call waits
                workers.processes.spawn()
            load_catalog()  # import every block once, before the first request
            server.warmed.clear()
            threading.Thread(target=_warm_then_set, args=(server.warmed,), name="jaxonomy-warm-up",
                             daemon=True).start()
            yield AppState(SessionRegistry(limits, stateless=stateless), workers, limits)
        finally:
            workers.close()  # worker processes end with the server, stopped by PID
            server.workers = None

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
