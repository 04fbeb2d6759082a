"""The hybrid simulator: solvers, the event loop, results, batch runs."""

from __future__ import annotations

import importlib

from ..framework.errors import SimulationError
from .options import SimulatorOptions
from .results import ResultsMode, ResultsOptions, SimulationResults, SimulationStats
from .simulator import simulate, simulate_segment

__all__ = ["SimulatorOptions", "ResultsOptions", "ResultsMode", "SimulationResults", "SimulationStats", "SimulationError", "simulate",
           "simulate_segment", "simulate_batch", "BatchSimulationResults", "Simulator", "ODESolver",
           "ODESolverOptions", "estimate_max_major_steps", "simulate_jacfwd", "scalar_cost_simulate", "Decay",
           "event_time_gradient", "event_time_jacobian", "event_times_gradient", "multi_event_time_gradient",
           "vmap_event_time_gradient", "vmap_event_times_gradient", "simulate_with_event_time_grad"]

# The rest of the subpackage's public names (as in Jaxonomy 3.1), loaded on first use.
_LAZY = {
    "simulate_batch": "batch", "BatchSimulationResults": "batch",
    "Simulator": "runners", "ODESolver": "runners", "ODESolverOptions": "runners",
    "estimate_max_major_steps": "runners", "simulate_jacfwd": "runners", "scalar_cost_simulate": "runners",
    "Decay": "decay",
    **{name: "event_gradients" for name in (
        "event_time_gradient", "event_time_jacobian", "event_times_gradient", "multi_event_time_gradient",
        "vmap_event_time_gradient", "vmap_event_times_gradient", "simulate_with_event_time_grad")},
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
