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
from .backend import backend, set_backend  # noqa: E402  (the proxy itself, not the submodule)
from . import logging  # noqa: E402,F401  (LOG_LEVEL / LOG_LEVELS apply on import)
from .framework.errors import JaxonomyError  # noqa: E402
from .framework.ports_decorator import ports  # noqa: E402
from .framework.validate import validate_diagram  # noqa: E402
from .precision import (  # noqa: E402
    PrecisionInfo,
    active_precision_policy,
    assert_float64_active,
    enable_persistent_jit_cache,
    precision_info,
    precision_policy,
)
from .simulation import SimulationResults, SimulatorOptions, simulate  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "LeafSystem",
    "DiagramBuilder",
    "Diagram",
    "LeafState",
    "Parameter",
    "parameters",
    "ports",
    "submodel_function",
    "validate_diagram",
    "StateMachineBuilder",
    "JaxonomyError",
    "backend",
    "set_backend",
    "linearize",
    "LinearizedSystem",
    "discretize",
    "findop",
    "with_observer",
    "trajopt",
    "simulate",
    "simulate_batch",
    "simulate_distributed",
    "simulate_jacfwd",
    "scalar_cost_simulate",
    "simulate_static_sweep",
    "simulate_with_event_time_grad",
    "Simulator",
    "SimulatorOptions",
    "SimulationResults",
    "BatchSimulationResults",
    "estimate_max_major_steps",
    "ODESolver",
    "ODESolverOptions",
    "Decay",
    "event_time_gradient",
    "event_time_jacobian",
    "event_times_gradient",
    "multi_event_time_gradient",
    "vmap_event_time_gradient",
    "vmap_event_times_gradient",
    "load_model",
    "load_model_from_dir",
    "library",
    "precision_info",
    "assert_float64_active",
    "PrecisionInfo",
    "precision_policy",
    "active_precision_policy",
    "enable_persistent_jit_cache",
    "__version__",
]

# Subpackages that pull in more code load on first use, keeping `import jaxonomy` fast.
_LAZY_SUBMODULES = {"library", "models", "analysis", "optimization", "simulation", "framework", "acausal", "uq"}
# Subpackages of the full design (API.md) that this version does not have; asking for one says so.
_NOT_BUILT: dict[str, str] = {}
_LAZY_ATTRIBUTES = {
    "simulate_batch": ("jaxonomy.simulation.batch", "simulate_batch"),
    "BatchSimulationResults": ("jaxonomy.simulation.batch", "BatchSimulationResults"),
    "linearize": ("jaxonomy.analysis.linearize", "linearize"),
    "LinearizedSystem": ("jaxonomy.analysis.linearize", "LinearizedSystem"),
    "discretize": ("jaxonomy.analysis", "discretize"),
    "findop": ("jaxonomy.analysis", "findop"),
    "with_observer": ("jaxonomy.analysis.observer", "with_observer"),
    "trajopt": ("jaxonomy.optimization.trajopt", "trajopt"),
    "StateMachineBuilder": ("jaxonomy.library.state_machine", "StateMachineBuilder"),
    "Simulator": ("jaxonomy.simulation.runners", "Simulator"),
    "ODESolver": ("jaxonomy.simulation.runners", "ODESolver"),
    "ODESolverOptions": ("jaxonomy.simulation.runners", "ODESolverOptions"),
    "estimate_max_major_steps": ("jaxonomy.simulation.runners", "estimate_max_major_steps"),
    "simulate_jacfwd": ("jaxonomy.simulation.runners", "simulate_jacfwd"),
    "scalar_cost_simulate": ("jaxonomy.simulation.runners", "scalar_cost_simulate"),
    "simulate_static_sweep": ("jaxonomy.simulation.sweeps", "simulate_static_sweep"),
    "simulate_distributed": ("jaxonomy.simulation.sweeps", "simulate_distributed"),
    "Decay": ("jaxonomy.simulation.decay", "Decay"),
    "load_model": ("jaxonomy.models.io", "load_model"),
    "load_model_from_dir": ("jaxonomy.models.io", "load_model_from_dir"),
    "event_time_gradient": ("jaxonomy.simulation.event_gradients", "event_time_gradient"),
    "event_time_jacobian": ("jaxonomy.simulation.event_gradients", "event_time_jacobian"),
    "event_times_gradient": ("jaxonomy.simulation.event_gradients", "event_times_gradient"),
    "multi_event_time_gradient": ("jaxonomy.simulation.event_gradients", "multi_event_time_gradient"),
    "vmap_event_time_gradient": ("jaxonomy.simulation.event_gradients", "vmap_event_time_gradient"),
    "vmap_event_times_gradient": ("jaxonomy.simulation.event_gradients", "vmap_event_times_gradient"),
    "simulate_with_event_time_grad": ("jaxonomy.simulation.event_gradients", "simulate_with_event_time_grad"),
}


def __getattr__(name: str):
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f"jaxonomy.{name}")
    if name in _LAZY_ATTRIBUTES:
        module, attr = _LAZY_ATTRIBUTES[name]
        return getattr(importlib.import_module(module), attr)
    if name in _NOT_BUILT:
        raise AttributeError(f"jaxonomy.{name} ({_NOT_BUILT[name]}) is not part of this version of jaxonomy yet")
    raise AttributeError(f"module 'jaxonomy' has no attribute {name!r}")
