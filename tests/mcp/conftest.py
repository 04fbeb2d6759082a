"""MCP tests: shared helpers, and `mcp_server` importable from a checkout whose editable install predates it."""

from __future__ import annotations

import os
import pathlib
import shutil
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def server_command(compile_cache: str | None = None) -> tuple[str, list[str], dict[str, str]]:
    """How to start the server over stdio: the `jaxonomy-mcp` console script when installed."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", MPLBACKEND="Agg")
    extra = ["--compile-cache", compile_cache] if compile_cache else []
    script = shutil.which("jaxonomy-mcp", path=str(pathlib.Path(sys.executable).parent))
    if script:
        return script, extra, env
    return sys.executable, ["-m", "mcp_server", *extra], env


@pytest.fixture(scope="session")
def compile_cache(tmp_path_factory):
    """One persistent XLA cache for the MCP tests: the stdio server reuses what the in-memory runs compiled
    (it only saves compile time; every program is still traced)."""
    from jax.experimental.compilation_cache import compilation_cache

    from mcp_server.server import enable_compile_cache

    path = str(tmp_path_factory.mktemp("jax_cache"))
    compilation_cache.reset_cache()
    enable_compile_cache(path)
    yield path
    compilation_cache.reset_cache()
    compilation_cache.set_cache_dir(None)


@pytest.fixture(autouse=True)
def _use_compile_cache(compile_cache):
    return compile_cache


@pytest.fixture
def stdio_params(compile_cache):
    from mcp import StdioServerParameters

    command, args, env = server_command(compile_cache)
    return StdioServerParameters(command=command, args=args, env=env, cwd=str(ROOT))
