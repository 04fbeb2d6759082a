"""`backend`: the numpy API of the array library the engine computes with.

Write block callbacks against `jx.backend` instead of importing `jax.numpy`
directly; attribute access forwards to the active backend's numpy module:

```python
import jaxonomy as jx

y = jx.backend.sin(jx.backend.array([0.0, 1.0]))
assert jx.backend.name == "jax"
```
"jax" is the only backend: the engine compiles every simulation with JAX, so
there is nothing to switch to, and `set_backend` says so instead of silently
doing nothing. The proxy holds no state of its own.
"""

from __future__ import annotations

import types
from typing import Any

import jax.numpy as jnp

from .framework.errors import OptionsError

__all__ = ["backend", "set_backend", "BACKENDS"]

# name -> numpy-API module; one entry, because every program is traced by JAX.
BACKENDS: dict[str, types.ModuleType] = {"jax": jnp}


class _BackendProxy:
    """Forwards attribute access to the active backend's numpy module."""

    __slots__ = ()

    @property
    def name(self) -> str:
        """The active backend's name ("jax")."""
        return "jax"

    @property
    def numpy(self) -> types.ModuleType:
        """The active backend's numpy module itself (`jax.numpy`)."""
        return BACKENDS[self.name]

    def __getattr__(self, attr: str) -> Any:
        # Only called when normal lookup fails, so `name` and `numpy` never get here.
        module = BACKENDS[self.name]
        try:
            return getattr(module, attr)
        except AttributeError:
            raise AttributeError(
                f"backend '{self.name}' ({module.__name__}) has no attribute {attr!r}"
            ) from None

    def __dir__(self) -> list[str]:
        return sorted(set(dir(BACKENDS[self.name])) | {"name", "numpy"})

    def __repr__(self) -> str:
        return f"<jaxonomy backend '{self.name}' ({BACKENDS[self.name].__name__})>"


backend = _BackendProxy()


def set_backend(name: str) -> None:
    """Select the array backend. Only "jax" exists, so this only checks `name`.

    Raises `OptionsError` for any other name ("numpy" included): the engine
    compiles every simulation with JAX, and a numpy backend would not run it.
    """
    if name not in BACKENDS:
        raise OptionsError(
            f"set_backend({name!r}): 'jax' is the only backend; the engine compiles every simulation with JAX. "
            "Use jax.numpy (or jx.backend) in block callbacks, and np.asarray(...) on results for NumPy arrays"
        )
