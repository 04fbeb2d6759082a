"""The hybrid simulator: solvers, the event loop, results, batch runs."""

from __future__ import annotations

from .options import SimulatorOptions
from .results import SimulationResults, SimulationStats
from .simulator import simulate, simulate_segment

__all__ = ["SimulatorOptions", "SimulationResults", "SimulationStats", "simulate", "simulate_segment"]
