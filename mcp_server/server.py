"""The Jaxonomy MCP server: `build_server()` returns an `MCPServer` with every tool registered.

```python
from mcp import Client
async with Client(build_server()) as client:
    await client.call_tool("list_blocks", {"category": "sources"})
```
"""

from __future__ import annotations

import contextlib
import logging
import threading
from typing import AsyncIterator

from mcp.server import MCPServer

from .limits import Limits
from .runner import Workers
from .sessions import SessionRegistry
from .tools import arguments, catalog, fit, linearize, models, simulate, sweep
from .tools._common import AppState

__all__ = ["build_server", "enable_compile_cache", "INSTRUCTIONS"]

log = logging.getLogger("jaxonomy.mcp")

INSTRUCTIONS = """\
Jaxonomy simulates hybrid dynamical systems (block diagrams: continuous ODEs, periodic discrete updates,
zero-crossing events) on JAX, with exact gradients.
Typical session: list_blocks / describe_block -> create_model -> add_block (answers with port names) ->
connect('block.port', 'block.port') -> validate_model -> simulate (summaries + small plot; get_signal for
samples). Then fit_parameters (exact gradients), linearize (A, B, C, D, poles), sweep (one batched run).
Custom equations: ExpressionODE / Expression blocks with formula strings (no Python code).
Errors say what to change in their first line; a failed call leaves the model as it was.
"""


_warm_up_started = threading.Event()


def _start_warm_up() -> None:
    """Start `_warm_up` once per process (when the first model is created, not while the catalog is browsed)."""
    if not _warm_up_started.is_set():
        _warm_up_started.set()
        threading.Thread(target=_warm_up, name="jaxonomy-warm-up", daemon=True).start()


def _warm_up() -> None:
    """Load what the first simulation needs (XLA backend, plotting, SciPy) while the agent is still
    building its model, so the first simulate does not pay for it."""
    try:
        import jax
        import jax.numpy as jnp
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
        from matplotlib.figure import Figure  # noqa: F401
        import scipy.signal  # noqa: F401

        jax.jit(lambda x: jnp.sin(x) + 1.0)(jnp.float64(0.0)).block_until_ready()
    except Exception:  # noqa: BLE001 - warming up is only an optimisation
        log.debug("warm-up failed", exc_info=True)


def enable_compile_cache(path: str) -> None:
    """Keep XLA executables in `path` across server restarts (JAX's persistent compilation cache): a model
    compiled once starts in a fraction of the time in the next session."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    compilation_cache.set_cache_dir(path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def build_server(limits: Limits | None = None) -> MCPServer:
    """A new server. One worker pool (`limits.worker_threads`) is shared by all its sessions."""
    limits = limits or Limits.from_env()
    workers = Workers(limits)

    @contextlib.asynccontextmanager
    async def lifespan(_server: MCPServer) -> AsyncIterator[AppState]:
        from jaxonomy.library.catalog import catalog as load_catalog

        load_catalog()  # import every block once, before the first request
        yield AppState(SessionRegistry(limits), workers, limits, warm_up=_start_warm_up)

    from jaxonomy import __version__

    server = MCPServer("jaxonomy", title="Jaxonomy", instructions=INSTRUCTIONS, version=__version__,
                       lifespan=lifespan, log_level="WARNING")
    for module in (catalog, models, simulate, fit, linearize, sweep, arguments):  # arguments: last
        module.register(server)
    return server
