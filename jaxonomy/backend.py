"""`backend`: the numpy API of the array library the engine computes with.

Write block callbacks against `jx.backend` instead of importing `jax.numpy`
directly; attribute access forwards to the active backend's numpy module:

```python
import jaxonomy as jx

y = jx.backend.sin(jx.backend.array([0.0, 1.0]))
assert jx.backend.name == "jax"
assert float(jx.backend.cond(True, lambda x: x + 1.0, lambda x: x - 1.0, 1.0)) == 2.0
```
"jax" is the only backend: the engine compiles every simulation with JAX, so
there is nothing to switch to, and `set_backend` says so instead of silently
doing nothing. The proxy holds no state of its own. For a run without
compilation (to step through callbacks in a debugger), use
`SimulatorOptions(enable_tracing=False)`: the same JAX program, un-jitted.

As in Jaxonomy 3.1, the proxy is also `jaxonomy.backend.numpy_api` (with
`active_backend`), and the control-flow primitives `cond`, `scan`,
`fori_loop`, `while_loop`, `switch` and `jit` are on it (as above) and in
this module (`from jaxonomy.backend import numpy_api as npa, cond`).
"""

from __future__ import annotations

import types
from typing import Any

import importlib

import jax
import jax.numpy as jnp

from .framework.errors import OptionsError

__all__ = ["backend", "numpy_api", "set_backend", "BACKENDS", "DEFAULT_BACKEND", "cond", "scan", "fori_loop",
           "while_loop", "switch", "jit", "ODESolver", "ODESolverOptions"]

DEFAULT_BACKEND = "jax"

# name -> numpy-API module; one entry, because every program is traced by JAX.
BACKENDS: dict[str, types.ModuleType] = {"jax": jnp}


# Control flow that block code written against the backend uses (not part of jax.numpy).
_CONTROL_FLOW = {
    "cond": jax.lax.cond,
    "scan": jax.lax.scan,
    "fori_loop": jax.lax.fori_loop,
    "while_loop": jax.lax.while_loop,
    "switch": jax.lax.switch,
    "jit": jax.jit,
}


class _BackendProxy:
    """Forwards attribute access to the active backend's numpy module."""

    __slots__ = ()

    @property
    def name(self) -> str:
        """The active backend's name ("jax")."""
        return "jax"

    @property
    def active_backend(self) -> str:
        """The active backend's name, as Jaxonomy 3.1 calls it (same as `name`)."""
        return self.name

    @property
    def numpy(self) -> types.ModuleType:
        """The active backend's numpy module itself (`jax.numpy`)."""
        return BACKENDS[self.name]

    def __getattr__(self, attr: str) -> Any:
        # Only called when normal lookup fails, so `name` and `numpy` never get here.
        if attr in _CONTROL_FLOW:
            return _CONTROL_FLOW[attr]
        module = BACKENDS[self.name]
        try:
            return getattr(module, attr)
        except AttributeError:
            raise AttributeError(
                f"backend '{self.name}' ({module.__name__}) has no attribute {attr!r}"
            ) from None

    def __dir__(self) -> list[str]:
        return sorted(set(dir(BACKENDS[self.name])) | {"name", "numpy", "active_backend"} | set(_CONTROL_FLOW))

    def __repr__(self) -> str:
        return f"<jaxonomy backend '{self.name}' ({BACKENDS[self.name].__name__})>"


backend = _BackendProxy()
numpy_api = backend  # Jaxonomy 3.1's name for the proxy
cond, scan, fori_loop, while_loop, switch, jit = (_CONTROL_FLOW[k] for k in
                                                  ("cond", "scan", "fori_loop", "while_loop", "switch", "jit"))

# Names of the simulation layer that Jaxonomy 3.1 also exported here, loaded on first use
# (the backend sits below the simulator).
_LAZY = {"ODESolver": "jaxonomy.simulation.runners", "ODESolverOptions": "jaxonomy.simulation.runners"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def set_backend(name: str) -> None:
    """Select the array backend. Only "jax" exists, so this only checks `name`.

    Raises `OptionsError` for any other name ("numpy" included): the engine
    compiles every simulation with JAX, and a numpy backend would not run it.
    """
    if name not in BACKENDS:
        raise OptionsError(
            f"set_backend({name!r}): 'jax' is the only backend; the engine compiles every simulation with JAX. "
            "Use jax.numpy (or jx.backend) in block callbacks, and np.asarray(...) on results for NumPy arrays; "
            "for a run without compilation pass SimulatorOptions(enable_tracing=False)"
        )
