"""Precision helpers and the persistent compilation cache."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxonomy import precision
from jaxonomy.framework.errors import JaxonomyError, OptionsError
from jaxonomy.precision import (
    PrecisionInfo,
    active_precision_policy,
    assert_float64_active,
    default_jit_cache_dir,
    enable_persistent_jit_cache,
    precision_info,
    precision_policy,
)


def _docstring_snippets(obj) -> list[str]:
    return re.findall(r"```python\n(.*?)```", obj.__doc__, flags=re.S)


def test_docstring_examples_run():
    jx = types.SimpleNamespace(**{name: getattr(precision, name) for name in precision.__all__})
    snippets = _docstring_snippets(precision) + _docstring_snippets(precision_policy)
    assert len(snippets) == 2
    for code in snippets:
        exec(textwrap.dedent(code).replace("import jaxonomy as jx\n", ""), {"jx": jx, "jnp": jnp})
    assert active_precision_policy() == "float64"


def test_precision_info_under_x64():
    info = precision_info()
    assert isinstance(info, PrecisionInfo)
    assert info.x64_enabled is True and info.policy == "float64"
    assert (info.float_dtype, info.int_dtype, info.complex_dtype) == ("float64", "int64", "complex128")
    assert info.eps == np.finfo(np.float64).eps
    assert info.tiny == np.finfo(np.float64).tiny and info.max == np.finfo(np.float64).max
    assert info.backend == jax.default_backend() and info.device_count >= 1
    assert info.jax_version == jax.__version__
    with pytest.raises(AttributeError):
        info.eps = 1.0  # frozen


def test_precision_policy_float32_restores_x64():
    assert_float64_active()
    with precision_policy("float32") as name:
        assert name == "float32"
        assert active_precision_policy() == "float32"
        assert jnp.asarray(1.0).dtype == jnp.float32
        info = precision_info()
        assert (info.float_dtype, info.int_dtype, info.x64_enabled) == ("float32", "int32", False)
        assert info.eps == np.finfo(np.float32).eps
        with pytest.raises(OptionsError, match="float64 is not active") as exc:
            assert_float64_active()
        message = str(exc.value)
        assert 'jax.config.update("jax_enable_x64", True)' in message and "JAX_ENABLE_X64" in message
        assert isinstance(exc.value, JaxonomyError)
        with precision_policy("float64"):  # nests
            assert jnp.asarray(1.0).dtype == jnp.float64
        assert active_precision_policy() == "float32"
    assert active_precision_policy() == "float64"
    assert jax.config.jax_enable_x64 is True
    assert jnp.asarray(1.0).dtype == jnp.float64


def test_simulate_under_float32_says_it_needs_float64():
    import jaxonomy as jx

    class Decay(jx.LeafSystem):
        def __init__(self):
            super().__init__(name="decay")
            self.declare_dynamic_parameter("k", 1.0)
            self.declare_continuous_state(default_value=jnp.array([1.0]), ode=lambda t, s, k: -k * s.continuous_state)
            self.declare_continuous_state_output(name="x")

    block = Decay()
    # Compiled under float64 first: a cached program must not hide the check.
    jx.simulate(block, block.create_context(), (0.0, 1.0))
    with precision_policy("float32"):
        for call in (lambda: jx.simulate(block, block.create_context(), (0.0, 1.0)),
                     lambda: jx.simulate_batch(block, (0.0, 1.0), param_batches={"k": jnp.ones(3)},
                                                       recorded_signals={"x": block.output_ports[0]})):
            with pytest.raises(OptionsError, match=r"simulating 'decay' \(time is kept in int64 ticks\) "
                                                   r"needs float64: JAX computes in float32") as exc:
                call()
            assert 'precision_policy("float32")' in str(exc.value)
    result = jx.simulate(block, block.create_context(), (0.0, 1.0))
    assert np.isclose(result.context.continuous_state[0], np.exp(-1.0), rtol=1e-5)


def test_precision_policy_restores_on_error():
    with pytest.raises(ZeroDivisionError):
        with precision_policy("float32"):
            1 / 0
    assert active_precision_policy() == "float64"
    assert jnp.asarray(1.0).dtype == jnp.float64


def test_precision_policy_rejects_unknown_name():
    with pytest.raises(OptionsError, match=r"precision_policy\('float16'\): the policy must be one of "
                                           r"\['float32', 'float64'\]"):
        with precision_policy("float16"):
            pass
    assert active_precision_policy() == "float64"


def test_default_jit_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_jit_cache_dir() == tmp_path / "jaxonomy" / "jit"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_jit_cache_dir() == tmp_path / "home" / ".cache" / "jaxonomy" / "jit"


def test_enable_persistent_jit_cache_rejects_bad_arguments(tmp_path):
    with pytest.raises(OptionsError, match="min_compile_time_secs must be >= 0, got -1"):
        enable_persistent_jit_cache(tmp_path, min_compile_time_secs=-1)
    with pytest.raises(OptionsError, match="min_entry_size_bytes must be >= 0, got -5"):
        enable_persistent_jit_cache(tmp_path, min_entry_size_bytes=-5)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OptionsError, match="exists and is not a directory"):
        enable_persistent_jit_cache(blocker)


# Run in fresh processes: the cache is process-wide JAX configuration, and the
# second process must load what the first wrote.
_CHILD = """
import sys
import jax
import jax.numpy as jnp
from jaxonomy.precision import enable_persistent_jit_cache

events = []
jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))
path = enable_persistent_jit_cache(sys.argv[1] if sys.argv[1] != "-" else None, min_compile_time_secs=0)
f = jax.jit(lambda x: jnp.sin(x) * 3.0 + jnp.cos(x))
f(jnp.arange(4.0)).block_until_ready()
print(path)
print("hit" if "/jax/compilation_cache/cache_hits" in events else "miss")
"""


def _run_child(arg: str, env: dict) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _CHILD, arg], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_persistent_cache_is_written_and_read_by_a_second_process(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    cache = tmp_path / "jit"
    first = _run_child(str(cache), env)
    assert first == [str(cache.resolve()), "miss"]
    assert any(p.name.startswith("jit__lambda") for p in cache.iterdir())
    second = _run_child(str(cache), env)
    assert second == [str(cache.resolve()), "hit"]


def test_persistent_cache_defaults_to_the_user_cache_dir(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XDG_CACHE_HOME": str(tmp_path)}
    path, _ = _run_child("-", env)
    assert path == str((tmp_path / "jaxonomy" / "jit").resolve())
    assert any((tmp_path / "jaxonomy" / "jit").iterdir())
