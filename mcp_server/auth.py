"""Bearer tokens for streamable HTTP: who may call the server, and as which principal.

Tokens come from a file (`--token-file PATH`, one `name token` pair per line, `#` comments)
or `JAXONOMY_MCP_TOKENS="alice:TOKEN1,bob:TOKEN2"`. Each token authenticates one principal
(its name): models belong to that principal (mcp_server/sessions.py), and the SDK binds an
HTTP session id to the token that opened it, so another token cannot use it. Tokens are
compared in constant time; a token shorter than 16 characters is refused at start-up.
"""

from __future__ import annotations

import hmac
import os
import pathlib

from mcp.server.auth.provider import AccessToken

__all__ = ["StaticTokenVerifier", "load_tokens", "MIN_TOKEN_LENGTH", "is_loopback"]

MIN_TOKEN_LENGTH = 16


class StaticTokenVerifier:
    """An SDK `TokenVerifier` over a fixed {token: principal} table."""

    def __init__(self, tokens: dict[str, str]):
        for token, name in tokens.items():
            if len(token) < MIN_TOKEN_LENGTH:
                raise ValueError(f"the token of {name!r} is shorter than {MIN_TOKEN_LENGTH} characters; use a long "
                                 "random one (python -c 'import secrets; print(secrets.token_urlsafe(32))')")
        self._tokens = [(token.encode(), name) for token, name in tokens.items()]

    async def verify_token(self, token: str) -> AccessToken | None:
        given = token.encode("utf-8", "replace")
        found = None
        for known, name in self._tokens:  # every entry compared, in constant time each
            if hmac.compare_digest(given, known):
                found = name
        return None if found is None else AccessToken(token=token, client_id=found, scopes=[])


def load_tokens(path: str | None = None, environ: dict[str, str] | None = None) -> dict[str, str]:
    """{token: principal} from `path` ("name token" lines) and JAXONOMY_MCP_TOKENS ("name:token,...")."""
    tokens: dict[str, str] = {}
    if path:
        for number, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split()
            if len(parts) != 2:
                raise ValueError(f"{path}:{number}: expected 'name token'")
            tokens[parts[1]] = parts[0]
    raw = (os.environ if environ is None else environ).get("JAXONOMY_MCP_TOKENS", "")
    for item in filter(None, (x.strip() for x in raw.split(","))):
        name, sep, token = item.partition(":")
        if not sep or not token:
            raise ValueError("JAXONOMY_MCP_TOKENS must look like 'alice:TOKEN1,bob:TOKEN2'")
        tokens[token] = name
    return tokens


def is_loopback(host: str) -> bool:
    return host in ("127.0.0.1", "localhost", "::1") or host.startswith("127.")
