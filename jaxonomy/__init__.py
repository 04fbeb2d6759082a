"""Jaxonomy: differentiable simulation of hybrid dynamical systems on JAX.

```python
import jaxonomy as jx
```
Importing enables float64 in JAX unless `JAX_ENABLE_X64` is set to false.
"""

from __future__ import annotations

import importlib
import os

import jax

if os.environ.get("JAX_ENABLE_X64", "true").lower() not in ("0", "false", "no"):
    jax.config.update("jax_enable_x64", True)

from .framework import (  # noqa: E402
    Diagram,
    DiagramBuilder,
    LeafState,
    LeafSystem,
    Parameter,
    parameters,
    submodel_function,
)
from .framework.errors import JaxonomyError  # noqa: E402
from .simulation import SimulationResults, SimulatorOptions, simulate  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Diagram",
    "DiagramBuilder",
    "JaxonomyError",
    "LeafState",
    "LeafSystem",
    "Parameter",
    "SimulationResults",
    "SimulatorOptions",
    "parameters",
    "simulate",
    "simulate_batch",
    "submodel_function",
    "linearize",
    "LinearizedSystem",
    "discretize",
    "findop",
    "trajopt",
    "StateMachineBuilder",
    "BatchSimulationResults",
    "library",
    "__version__",
]

# Subpackages that pull in more code load on first use, keeping `import jaxonomy` fast.
_LAZY_SUBMODULES = {"library", "models", "analysis", "optimization", "uq", "acausal", "simulation", "framework"}
_LAZY_ATTRIBUTES = {
    "simulate_batch": ("jaxonomy.simulation.batch", "simulate_batch"),
    "BatchSimulationResults": ("jaxonomy.simulation.batch", "BatchSimulationResults"),
    "linearize": ("jaxonomy.analysis.linearize", "linearize"),
    "LinearizedSystem": ("jaxonomy.analysis.linearize", "LinearizedSystem"),
    "discretize": ("jaxonomy.analysis", "discretize"),
    "findop": ("jaxonomy.analysis", "findop"),
    "trajopt": ("jaxonomy.optimization.trajopt", "trajopt"),
    "StateMachineBuilder": ("jaxonomy.library.state_machine", "StateMachineBuilder"),
}


def __getattr__(name: str):
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f"jaxonomy.{name}")
    if name in _LAZY_ATTRIBUTES:
        module, attr = _LAZY_ATTRIBUTES[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'jaxonomy' has no attribute {name!r}")
