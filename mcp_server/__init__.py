"""The Jaxonomy MCP server (`jaxonomy-mcp`, `python -m mcp_server`).

`build_server()` makes an `MCPServer` with the tools; `main()` in
`mcp_server.__main__` runs it over stdio (default) or streamable HTTP.
"""

from __future__ import annotations

from .limits import Limits
from .server import INSTRUCTIONS, build_server

__all__ = ["build_server", "Limits", "INSTRUCTIONS"]
