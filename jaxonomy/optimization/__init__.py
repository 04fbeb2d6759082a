"""Native JAX optimisation: a QP solver, an SQP solver and trajectory optimisation.

- `solve_qp`: convex QPs by a primal-dual interior point method (jit, vmap,
  implicit differentiation).
- `solve_least_squares_nlp`: Gauss-Newton SQP for constrained nonlinear
  least squares, built on `solve_qp`.
- `trajopt`: open-loop optimal control of a block by direct shooting, direct
  transcription or Hermite-Simpson collocation.
"""

from __future__ import annotations

from .qp import QPSolution, inequality_rows, solve_qp

__all__ = ["QPSolution", "inequality_rows", "solve_qp"]
