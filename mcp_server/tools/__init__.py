"""The server's tools, one family per module; each module has `register(server)`."""
