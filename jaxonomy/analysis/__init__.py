"""Linear analysis: linearisation, operating points, discretisation, frequency and time responses.

```python
from jaxonomy.analysis import linearize, findop, bode_data, margins, step_response

op = findop(diagram, ctx, inputs=["plant.0"], u0=[0.0])
lin = linearize(diagram, op.context, inputs=["plant.0"], outputs=["plant.0"], u0=op)
margins(lin)           # gain/phase margins and crossover frequencies
```
Everything returns plain arrays and dataclasses; plots are in
`jaxonomy.analysis.plotting` (matplotlib is imported only there).
"""

from __future__ import annotations

from .discretize import DISCRETIZATION_METHODS, discretize, discretize_matrices
from .findop import findop
from .frequency import (
    BodeData,
    FrequencyResponse,
    NyquistData,
    PoleZeroMap,
    StabilityMargins,
    bode_data,
    frequency_response,
    margins,
    nyquist_data,
    pole_zero_map,
)
from .linearize import LinearizedSystem, OperatingPoint, linearize, linearize_model, linearize_to_lti
from .observer import with_observer
from .open_loop import OpenLoopModel, open_loop
from .state_space import StateSpaceData, as_state_space
from .time_response import TimeResponse, impulse_response, step_response

__all__ = [
    "with_observer",
    "BodeData",
    "DISCRETIZATION_METHODS",
    "FrequencyResponse",
    "LinearizedSystem",
    "NyquistData",
    "OpenLoopModel",
    "OperatingPoint",
    "PoleZeroMap",
    "StabilityMargins",
    "StateSpaceData",
    "TimeResponse",
    "as_state_space",
    "bode_data",
    "discretize",
    "discretize_matrices",
    "findop",
    "frequency_response",
    "impulse_response",
    "linearize",
    "linearize_model",
    "linearize_to_lti",
    "margins",
    "nyquist_data",
    "open_loop",
    "pole_zero_map",
    "step_response",
]
