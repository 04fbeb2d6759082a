"""File access: over MCP, blocks read only regular files inside the configured data directories."""

from __future__ import annotations

import os

import anyio
import pytest
from mcp import Client

import jaxonomy as jx
from jaxonomy.library.data_source import file_reader
from mcp_server.files import FileAccessError, FilePolicy, installed, resolve_data_path
from mcp_server.server import build_server


@pytest.fixture
def tree(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "ok.csv").write_text("time,value\n0,1.0\n1,2.0\n2,3.0\n")
    secret = tmp_path / "secret.csv"
    secret.write_text("time,value\n0,42.0\n1,43.0\n")
    (data / "escape.csv").symlink_to(secret)
    (data / "inner.csv").symlink_to(data / "ok.csv")
    os.mkfifo(data / "fifo.csv")
    (data / "big.npy").write_bytes(b"\x00" * (2 * 2**20))
    return tmp_path, data, secret


def test_resolve_data_path_stays_inside(tree):
    root, data, secret = tree
    assert resolve_data_path("ok.csv", [data]) == data / "ok.csv"
    assert resolve_data_path(str(data / "ok.csv"), [data]) == data / "ok.csv"
    assert resolve_data_path("inner.csv", [data]) == data / "ok.csv"  # a symlink that stays inside
    with pytest.raises(FileAccessError, match="this server reads no files .*--data-dir DIR"):
        resolve_data_path("ok.csv", [])
    with pytest.raises(FileAccessError, match="contains '..'"):
        resolve_data_path("../secret.csv", [data])
    with pytest.raises(FileAccessError, match="is outside the server's data directories"):
        resolve_data_path("escape.csv", [data])  # symlink escape
    # Outside: the same answer whether the file exists or not.
    exists = pytest.raises(FileAccessError, match="is outside the server's data directories")
    with exists:
        resolve_data_path(str(secret), [data])
    with pytest.raises(FileAccessError, match="is outside the server's data directories"):
        resolve_data_path(str(root / "nope.csv"), [data])
    with pytest.raises(FileAccessError, match="no file 'nope.csv' in the data directories"):
        resolve_data_path("nope.csv", [data])
    with pytest.raises(FileAccessError, match="NUL byte"):
        resolve_data_path("ok\x00.csv", [data])


def test_policy_reads_only_small_regular_files(tree):
    _root, data, _secret = tree
    policy = FilePolicy((str(data),), max_bytes=2**20, timeout_s=5.0)
    assert policy.read("ok.csv").startswith(b"time,value")
    with pytest.raises(FileAccessError, match="is not a regular file"):
        policy.read("fifo.csv")  # opened non-blocking: returns at once instead of hanging
    with pytest.raises(FileAccessError, match="is 2.0 MB; the server reads files up to 1 MB"):
        policy.read("big.npy")
    with pytest.raises(FileAccessError, match="outside"):
        FilePolicy(("/dev",)).read("/etc/hostname")
    with pytest.raises(FileAccessError, match="not a regular file"):
        FilePolicy(("/dev",)).read("/dev/zero")


def test_data_source_through_a_policy_and_inline(tree):
    _root, data, secret = tree
    kwargs = dict(header_as_first_row=True, data_columns="value", time_samples_as_column=True, time_column="time")
    # Plain Python: any path.
    assert file_reader.get() is None
    plain = jx.library.DataSource(str(secret), **kwargs)
    with installed(FilePolicy((str(data),))):
        allowed = jx.library.DataSource("ok.csv", **kwargs)
        with pytest.raises(jx.JaxonomyError, match="DataSource.*file_name=.*is outside the server's data"):
            jx.library.DataSource(str(secret), **kwargs)
    inline = jx.library.DataSource(data=[[0, 1.0], [1, 2.0], [2, 3.0]], column_names=["time", "value"], **kwargs)
    for block, expected in ((plain, [42.0, 43.0]), (allowed, [1.0, 2.0, 3.0]), (inline, [1.0, 2.0, 3.0])):
        ctx = block.create_context()
        values = [float(block.output_ports[0].eval(ctx.with_time(float(t)))) for t in range(len(expected))]
        assert values == expected
    with pytest.raises(jx.JaxonomyError, match="give either file_name .* or data .*not both"):
        jx.library.DataSource("ok.csv", data=[[0, 1]])
    with pytest.raises(jx.JaxonomyError, match="column_names has 1 names for 2 columns"):
        jx.library.DataSource(data=[[0, 1]], column_names=["t"])
    with pytest.raises(jx.JaxonomyError, match="data is not a table of numbers"):
        jx.library.DataSource(data=[[0, 1], [2]])


def _add_data_source(server, params):
    async def main():
        with anyio.fail_after(120):
            return await session()

    async def session():
        async with Client(server) as client:
            m = (await client.call_tool("create_model", {"name": "files"})).structured_content["model_id"]
            added = await client.call_tool("add_block", {"model_id": m, "block_type": "DataSource", "name": "e",
                                                         "parameters": params})
            listed = await client.call_tool("list_blocks", {"query": "Gain"})
            return added, listed

    return anyio.run(main)


def test_mcp_reads_no_file_by_default_and_only_data_dirs_when_configured(tree, monkeypatch):
    monkeypatch.delenv("JAXONOMY_MCP_DATA_DIRS", raising=False)
    _root, data, secret = tree
    params = {"file_name": str(secret), "header_as_first_row": True, "data_columns": "value",
              "time_samples_as_column": True, "time_column": "time"}
    added, listed = _add_data_source(build_server(), params)
    assert added.is_error and "this server reads no files" in added.content[0].text
    assert "not a model-level parameter" not in added.content[0].text
    assert not listed.is_error

    server = build_server(data_dirs=[str(data)])
    added, _ = _add_data_source(server, params)
    assert added.is_error and "is outside the server's data directories" in added.content[0].text
    added, _ = _add_data_source(server, dict(params, file_name="escape.csv"))
    assert added.is_error and "outside" in added.content[0].text
    added, listed = _add_data_source(server, dict(params, file_name="fifo.csv"))
    assert added.is_error and "not a regular file" in added.content[0].text and not listed.is_error
    added, _ = _add_data_source(server, dict(params, file_name="ok.csv"))
    assert not added.is_error, added.content[0].text
    added, _ = _add_data_source(build_server(), {"data": [[0, 1.0], [1, 2.0]], "data_columns": "1",
                                                 "time_samples_as_column": True})
    assert not added.is_error, added.content[0].text
