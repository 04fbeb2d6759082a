"""Floating-point precision and JAX's persistent compilation cache.

`import jaxonomy` turns on float64 (x64) unless `JAX_ENABLE_X64=false` is set.
These helpers report what is active, check it, switch it for a block of code,
and let compiled programs survive between processes:

```python
import jaxonomy as jx

info = jx.precision_info()          # PrecisionInfo(x64_enabled=True, float_dtype='float64', ...)
jx.assert_float64_active()          # raises OptionsError when x64 is off
with jx.precision_policy("float32"):
    assert jx.active_precision_policy() == "float32"
assert jx.active_precision_policy() == "float64"
```
All state lives in JAX's own configuration; this module keeps none.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
from typing import Iterator

import jax
import jax.numpy as jnp
import numpy as np

from .framework.errors import OptionsError

__all__ = [
    "PrecisionInfo",
    "precision_info",
    "assert_float64_active",
    "precision_policy",
    "active_precision_policy",
    "enable_persistent_jit_cache",
    "default_jit_cache_dir",
]

POLICIES = ("float32", "float64")

_ENABLE_X64_HINT = (
    'call jax.config.update("jax_enable_x64", True) before creating any arrays, '
    "or unset JAX_ENABLE_X64=false in the environment (import jaxonomy enables x64 by default), "
    'and call it outside any jx.precision_policy("float32") block'
)


@dataclasses.dataclass(frozen=True)
class PrecisionInfo:
    """What JAX computes with right now (in this thread).

    - `x64_enabled`: float64/int64 are available (`jax_enable_x64`).
    - `policy`: "float64" or "float32", as `active_precision_policy()`.
    - `float_dtype`, `int_dtype`, `complex_dtype`: what `jnp.asarray` gives a
      Python float, int and complex.
    - `eps`, `tiny`, `max`: machine epsilon, smallest normal and largest finite
      value of `float_dtype`.
    - `backend`: the default platform ("cpu", "gpu", "tpu"); `device_count`
      its devices; `jax_version`.
    - `env_enable_x64`: the `JAX_ENABLE_X64` environment variable, or None.
    """

    x64_enabled: bool
    policy: str
    float_dtype: str
    int_dtype: str
    complex_dtype: str
    eps: float
    tiny: float
    max: float
    backend: str
    device_count: int
    jax_version: str
    env_enable_x64: str | None


def _x64_enabled() -> bool:
    # jax.config reads the thread-local value that `jax.enable_x64(...)` sets, so
    # this is right inside `precision_policy` blocks too.
    return bool(jax.config.jax_enable_x64)


def active_precision_policy() -> str:
    """ "float64" when JAX's x64 mode is on (in this thread), else "float32"."""
    return "float64" if _x64_enabled() else "float32"


def precision_info() -> PrecisionInfo:
    """A `PrecisionInfo` snapshot of JAX's current precision and platform."""
    float_dtype = jnp.asarray(1.0).dtype
    finfo = np.finfo(float_dtype)
    return PrecisionInfo(
        x64_enabled=_x64_enabled(),
        policy=active_precision_policy(),
        float_dtype=str(float_dtype),
        int_dtype=str(jnp.asarray(1).dtype),
        complex_dtype=str(jnp.asarray(1j).dtype),
        eps=float(finfo.eps),
        tiny=float(finfo.tiny),
        max=float(finfo.max),
        backend=jax.default_backend(),
        device_count=jax.device_count(),
        jax_version=jax.__version__,
        env_enable_x64=os.environ.get("JAX_ENABLE_X64"),
    )


def assert_float64_active() -> None:
    """Raise `OptionsError` unless JAX computes in float64.

    The message says how to turn x64 on. Use it at the top of a script whose
    results need double precision (tight tolerances, stiff models, gradients
    checked against finite differences).
    """
    if not _x64_enabled():
        raise _float32_error("float64 is not active")


def require_float64(what: str) -> None:
    """Raise `OptionsError` unless JAX computes in float64; the message starts
    with `what` (for example "simulating 'plant'") followed by "needs float64"."""
    if not _x64_enabled():
        raise _float32_error(f"{what} needs float64")


def _float32_error(head: str) -> OptionsError:
    env = os.environ.get("JAX_ENABLE_X64")
    cause = f" (JAX_ENABLE_X64={env!r} in the environment)" if env is not None else ""
    return OptionsError(f"{head}: JAX computes in float32{cause}; {_ENABLE_X64_HINT}")


@contextlib.contextmanager
def precision_policy(name: str) -> Iterator[str]:
    """Compute in `name` ("float32" or "float64") inside the `with` block.

    It sets JAX's x64 flag for the current thread (`jax.enable_x64`) and
    restores the previous value on exit, also when the block raises. Arrays
    made inside keep their dtype afterwards; functions jitted inside are
    compiled again outside, because x64 is part of JAX's compile key. Yields
    the policy name. Raises `OptionsError` for another name.

    ```python
    with jx.precision_policy("float32"):
        assert jnp.asarray(1.0).dtype == jnp.float32
    ```
    """
    if name not in POLICIES:
        raise OptionsError(f"precision_policy({name!r}): the policy must be one of {list(POLICIES)}")
    with jax.enable_x64(name == "float64"):
        yield name


def default_jit_cache_dir() -> pathlib.Path:
    """`$XDG_CACHE_HOME/jaxonomy/jit`, or `~/.cache/jaxonomy/jit` when it is unset."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "jaxonomy" / "jit"


def enable_persistent_jit_cache(
    path: str | os.PathLike | None = None,
    *,
    min_compile_time_secs: float = 1.0,
    min_entry_size_bytes: int = 0,
) -> pathlib.Path:
    """Turn on JAX's persistent compilation cache and return its directory.

    Programs whose compilation took at least `min_compile_time_secs` (and whose
    serialised size is at least `min_entry_size_bytes`) are written to `path`
    (default `default_jit_cache_dir()`), and a later process with the same JAX
    version, device and program loads them instead of compiling again. The
    directory is created if needed. Pass `min_compile_time_secs=0` to cache
    every program, small ones included.

    Raises `OptionsError` for a negative threshold, or when `path` exists and
    is not a directory.
    """
    if min_compile_time_secs < 0:
        raise OptionsError(f"enable_persistent_jit_cache: min_compile_time_secs must be >= 0, "
                           f"got {min_compile_time_secs}")
    if min_entry_size_bytes < 0:
        raise OptionsError(f"enable_persistent_jit_cache: min_entry_size_bytes must be >= 0, "
                           f"got {min_entry_size_bytes}")
    directory = pathlib.Path(path).expanduser() if path is not None else default_jit_cache_dir()
    if directory.exists() and not directory.is_dir():
        raise OptionsError(f"enable_persistent_jit_cache: {str(directory)!r} exists and is not a directory; "
                           "pass another path")
    directory.mkdir(parents=True, exist_ok=True)
    directory = directory.resolve()
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_secs))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", int(min_entry_size_bytes))
    return directory
