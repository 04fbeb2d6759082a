"""Native JAX optimisation: a QP solver, an SQP solver and trajectory optimisation.

- `solve_qp`: convex QPs by a primal-dual interior point method (jit, vmap,
  implicit differentiation of the KKT conditions).
- `solve_least_squares_nlp`: Gauss-Newton SQP for constrained nonlinear
  least squares, built on `solve_qp`.
- `trajopt`: open-loop optimal control of a block by direct shooting, direct
  transcription or Hermite-Simpson collocation.
- `fit_parameters`: fit dynamic parameters of a diagram to measured signals, with exact derivatives
  through `simulate` (trust-region least squares or L-BFGS-B, bounds).
- `plant_functions`, `linearize_plant`: a block's x' = f(x, u) and y = h(x, u)
  as pure functions of a flat state.
"""

from __future__ import annotations

from .fitting import FitError, FitResult, fit_parameters
from .plant import PlantFunctions, linearize_plant, plant_functions, rk4_step
from .qp import QPSolution, inequality_rows, solve_qp
from .sqp import NLPSolution, solve_least_squares_nlp
from .trajopt import METHODS, TrajectoryProblem, TrajectoryResult, trajopt

__all__ = [
    "FitError",
    "FitResult",
    "METHODS",
    "NLPSolution",
    "PlantFunctions",
    "QPSolution",
    "TrajectoryProblem",
    "TrajectoryResult",
    "inequality_rows",
    "fit_parameters",
    "linearize_plant",
    "plant_functions",
    "rk4_step",
    "solve_least_squares_nlp",
    "solve_qp",
    "trajopt",
]
