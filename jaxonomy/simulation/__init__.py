"""The hybrid simulator: solvers, the event loop, results, batch runs."""

from __future__ import annotations

from .options import SimulatorOptions
from .results import SimulationResults, SimulationStats
from .simulator import simulate

__all__ = ["SimulatorOptions", "SimulationResults", "SimulationStats", "simulate"]
