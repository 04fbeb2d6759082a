"""Launcher: `python -m jaxonomy.mcp.server [--transport ...]` runs `mcp_server.__main__.main` (every tool)."""
if __name__ == "__main__":
    import sys

    from mcp_server.__main__ import main

    sys.exit(main())
