"""Classical fixed-step Runge-Kutta 4 with cubic Hermite dense output."""

from __future__ import annotations

import jax.numpy as jnp

from .base import Solver, StepResult, Tolerances

__all__ = ["RK4"]


class RK4(Solver):
    name = "rk4"
    order = 4
    adaptive = False
    fsal = True

    def __init__(self, step_size: float = 0.01):
        self.step_size = float(step_size)

    def init(self, rhs, t0, x0):
        return rhs(t0, x0)

    def attempt(self, rhs, t, x, h, k1, tol: Tolerances) -> StepResult:
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        x1 = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        f1 = rhs(t + h, x1)
        failed = ~jnp.all(jnp.isfinite(x1))
        dense = (x, x1, h * k1, h * f1)
        return StepResult(~failed, x1, jnp.asarray(self.step_size), dense, f1, failed)

    @staticmethod
    def interpolate(dense, theta):
        x0, x1, hf0, hf1 = dense
        t2, t3 = theta * theta, theta * theta * theta
        return ((2 * t3 - 3 * t2 + 1) * x0 + (t3 - 2 * t2 + theta) * hf0
                + (-2 * t3 + 3 * t2) * x1 + (t3 - t2) * hf1)
