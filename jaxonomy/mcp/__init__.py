"""`python -m jaxonomy.mcp.server` starts the MCP server (the seed's documented launcher); the server itself is
the `mcp_server` package (`jaxonomy-mcp`). Nothing here is imported by `import jaxonomy`."""
