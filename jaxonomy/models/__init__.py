"""Example systems (Pendulum, VanDerPol, ...), the declarative model spec, and its runtime.

The example systems are in `examples.py`; the JSON-serialisable model spec used
by the MCP server and the command line is in `spec.py` and `build.py`.
`runtime.py` compiles a spec once per structure and runs it with new values
(`CompiledModel`: simulate, sweep, linearize; `ModelCache`); the MCP server's
tools reach the engine only through it (`mcp_server/operations.py`).
"""

from __future__ import annotations

from .examples import *  # noqa: F401,F403
from .examples import __all__ as _examples_all

__all__ = list(_examples_all)
