"""The Jaxonomy MCP server (`jaxonomy-mcp`, `python -m mcp_server`).

`build_server()` makes an `MCPServer` with the tools; `main()` in
`mcp_server.__main__` runs it over stdio (default) or streamable HTTP.
"""

from __future__ import annotations

from typing import Any

from .limits import Limits

__all__ = ["build_server", "Limits", "INSTRUCTIONS"]


def __getattr__(name: str) -> Any:
    # Imported on first use, so the worker process (mcp_server.worker) starts without the server.
    if name in ("build_server", "INSTRUCTIONS"):
        from . import server

        return getattr(server, name)
    raise AttributeError(f"module 'mcp_server' has no attribute {name!r}")
