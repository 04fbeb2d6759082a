"""What every ODE solver gives the hybrid loop.

A solver works on one flat state vector `x` and a right-hand side
`rhs(t, x) -> xdot` (a closure over parameters and the non-continuous state).
`attempt` tries one step of size `h` and says whether it was accepted, the
new state, a dense-output payload for event location, and the next step size.
"""

from __future__ import annotations

import abc
from typing import Any, Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Solver", "Tolerances", "StepResult", "error_norm", "initial_step"]


class Tolerances(NamedTuple):
    rtol: float
    atol: float
    h_min: float
    h_max: float


class StepResult(NamedTuple):
    accepted: jax.Array
    x1: jax.Array
    h_next: jax.Array
    dense: Any
    aux: Any
    failed: jax.Array  # non-finite error estimate or solver breakdown


def error_norm(err, x0, x1, tol: Tolerances):
    """RMS norm of the error, scaled by atol + rtol*max(|x0|, |x1|) (Hairer & Wanner).

    Only step-size control reads it, and step sizes are constants to autodiff; it is
    cut from the derivative here, which also keeps sqrt'(0) = inf (a zero error, e.g.
    a state at rest) from turning a zero cotangent into NaN."""
    if err.size == 0:
        return jnp.asarray(0.0)
    err, x0, x1 = jax.lax.stop_gradient((err, x0, x1))
    scale = tol.atol + tol.rtol * jnp.maximum(jnp.abs(x0), jnp.abs(x1))
    return jnp.sqrt(jnp.mean((err / scale) ** 2))


def initial_step(rhs: Callable, t0, x0, f0, order: int, tol: Tolerances):
    """Starting step size, as in Hairer, Norsett & Wanner, Solving ODEs I, II.4."""
    if x0.size == 0:
        return jnp.asarray(tol.h_max)
    scale = tol.atol + tol.rtol * jnp.abs(x0)
    d0 = jnp.sqrt(jnp.mean((x0 / scale) ** 2))
    d1 = jnp.sqrt(jnp.mean((f0 / scale) ** 2))
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
    h0 = jnp.minimum(h0, tol.h_max)
    x1 = x0 + h0 * f0
    f1 = rhs(t0 + h0, x1)
    d2 = jnp.sqrt(jnp.mean(((f1 - f0) / scale) ** 2)) / h0
    dmax = jnp.maximum(d1, d2)
    h1 = jnp.where(dmax <= 1e-15, jnp.maximum(1e-6, h0 * 1e-3), (0.01 / dmax) ** (1.0 / (order + 1)))
    h = jnp.minimum(100 * h0, h1)
    return jnp.clip(jnp.where(jnp.isfinite(h), h, 1e-6), tol.h_min, tol.h_max)


class Solver(abc.ABC):
    """The protocol the hybrid loop uses: every solver derives from this class.

    - `order`: the order of the method (the initial-step estimate reads it);
      `adaptive`: whether `attempt` controls the step size; `fsal`: whether the
      last stage's derivative is reused as the next step's first (kept in `aux`).
    - `init(rhs, t0, x0) -> aux`: the solver's carried state at a (re)start.
    - `initial_h(rhs, t0, x0, aux, tol)`: the first step size (Hairer's estimate
      by default).
    - `attempt(rhs, t, x, h, aux, tol) -> StepResult`: one step attempt.
    - `interpolate(dense, theta)`: the state at t + theta h from `StepResult.dense`.
    """

    order: ClassVar[int]
    adaptive: ClassVar[bool]
    fsal: ClassVar[bool]

    @abc.abstractmethod
    def init(self, rhs: Callable, t0, x0) -> Any:
        """The carried state (`aux`) at a start or restart."""

    def initial_h(self, rhs: Callable, t0, x0, aux, tol: Tolerances):
        """The first step size: Hairer, Norsett & Wanner's estimate for this order (aux is f(t0, x0))."""
        return initial_step(rhs, t0, x0, aux, self.order, tol)

    @abc.abstractmethod
    def attempt(self, rhs: Callable, t, x, h, aux, tol: Tolerances) -> StepResult:
        """One step attempt from (t, x) of size h."""

    @staticmethod
    @abc.abstractmethod
    def interpolate(dense, theta):
        """The state at fraction theta of the step described by `dense`."""
