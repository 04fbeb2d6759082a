"""The simulation errors under the module path of Jaxonomy 3.1 (`jaxonomy.simulation.errors`).

The classes are those of `jaxonomy.framework.errors`.
"""

from __future__ import annotations

from ..framework.errors import (
    BufferFullError,
    JaxonomyError,
    OptionsError,
    SimulationError,
    StepBudgetExceededError,
    ZenoError,
)

__all__ = ["JaxonomyError", "SimulationError", "StepBudgetExceededError", "BufferFullError", "ZenoError",
           "OptionsError"]
