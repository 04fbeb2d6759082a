"""Sessions belong to a principal and a connection; closing frees them; strangers cannot evict."""

from __future__ import annotations

import gc

import pytest

from mcp_server.errors import ToolError
from mcp_server.limits import Limits
from mcp_server.sessions import SessionRegistry


class Connection:
    """Stands in for the SDK's per-connection object (weakly referenced by the registry)."""


def test_a_closed_connection_frees_its_session():
    registry = SessionRegistry(Limits())
    conn = Connection()
    session = registry.for_connection(conn, "local", "sid-1")
    assert registry.for_connection(conn, "local", "sid-1") is session
    assert len(registry.sessions) == 1
    del conn, session
    gc.collect()
    assert registry.sessions == {}


def test_eviction_stays_within_a_principal_and_a_full_server_refuses_strangers():
    registry = SessionRegistry(Limits(max_sessions=3, max_sessions_per_principal=2))
    alice = [Connection() for _ in range(3)]
    first = registry.for_connection(alice[0], "token:alice", "a0")
    registry.for_connection(alice[1], "token:alice", "a1")
    registry.for_connection(alice[2], "token:alice", "a2")  # over her own limit: her oldest goes
    assert first.key not in registry.sessions and len(registry.principal_sessions("token:alice")) == 2
    bob = Connection()
    registry.for_connection(bob, "token:bob", "b0")
    with pytest.raises(ToolError, match="the server holds its limit of 3 sessions"):
        registry.for_connection(Connection(), "token:carol", "c0")
    assert len(registry.principal_sessions("token:alice")) == 2  # carol evicted nobody


def test_stateless_sessions_are_per_principal():
    registry = SessionRegistry(Limits(), stateless=True)
    a1 = registry.for_connection(Connection(), "token:alice", "s1")
    a2 = registry.for_connection(Connection(), "token:alice", "s2")
    b = registry.for_connection(Connection(), "token:bob", "s3")
    assert a1 is a2 and b is not a1
    with pytest.raises(ToolError, match="belongs to another client"):
        registry.get(("principal", "token:alice"), "token:bob")
