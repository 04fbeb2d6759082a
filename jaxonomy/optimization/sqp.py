"""Gauss-Newton SQP for constrained nonlinear least squares, in JAX.

```
minimize    0.5 |r(z)|^2
subject to  c(z) = 0,   lb <= z <= ub
```
Each iteration linearises r and c (`jax.jacfwd`) and solves the QP

```
minimize    0.5 d'(J'J + mu I) d + (J'r)'d
subject to  c + C d = 0,   lb - z <= d <= ub - z
```
with `solve_qp`, then takes a backtracking step on the exact-penalty merit
0.5 |r|^2 + nu |c|_1 (nu follows the QP's equality multipliers). The
Levenberg damping mu grows when a step is rejected and shrinks when a full
step is accepted. Optimal-control costs are sums of squares, so J'J is the
natural (positive semidefinite) Hessian model.

The whole solve is one `jax.lax.while_loop`: it runs under `jax.jit` and
`jax.vmap`, inside a simulation's periodic update. It is not meant to be
differentiated (the result is a local minimiser; use the QP solver's
implicit gradients for linear problems).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .qp import solve_qp

__all__ = ["NLPSolution", "solve_least_squares_nlp"]


class NLPSolution(NamedTuple):
    """`z` the solution, `cost` 0.5|r|^2, `violation` max |c| and bound excess,
    `step` the last step's infinity norm, `iterations`, `converged`."""

    z: jax.Array
    cost: jax.Array
    violation: jax.Array
    step: jax.Array
    iterations: jax.Array
    converged: jax.Array


def solve_least_squares_nlp(residual: Callable, z0, constraint: Callable | None = None, lb=None, ub=None, *,
                            max_iter: int = 30, tol: float = 1e-8, damping: float = 1e-6,
                            qp_iterations: int = 40) -> NLPSolution:
    """Minimise 0.5 |residual(z)|^2 subject to constraint(z) = 0 and lb <= z <= ub.

    `z0` is the starting point (clipped to the bounds). Stops when the step
    and the constraint violation are below `tol` (scaled by 1 + |z|), or after
    `max_iter` iterations. Returns an `NLPSolution`; does not raise.
    """
    z0 = jnp.asarray(z0, jnp.float64)
    n = z0.shape[0]
    lb = jnp.full((n,), -jnp.inf) if lb is None else jnp.broadcast_to(jnp.asarray(lb, jnp.float64), (n,))
    ub = jnp.full((n,), jnp.inf) if ub is None else jnp.broadcast_to(jnp.asarray(ub, jnp.float64), (n,))
    has_c = constraint is not None
    c_fn = constraint if has_c else (lambda z: jnp.zeros((0,)))
    z0 = jnp.clip(z0, lb, ub)

    def merit(z, nu):
        r = residual(z)
        return 0.5 * r @ r + nu * jnp.sum(jnp.abs(c_fn(z)))

    def violation(z):
        c = c_fn(z)
        return jnp.max(jnp.abs(c), initial=0.0)

    def cond(carry):
        z, nu, mu, k, step, done = carry
        return (k < max_iter) & ~done

    def body(carry):
        z, nu, mu, k, _, _ = carry
        r, J = residual(z), jax.jacfwd(residual)(z)
        c, Cj = c_fn(z), jax.jacfwd(c_fn)(z)
        H = J.T @ J
        H = 0.5 * (H + H.T) + mu * (1.0 + jnp.max(jnp.abs(jnp.diag(H)))) * jnp.eye(n)
        g = J.T @ r
        sol = solve_qp(H, g, A=Cj if has_c else None, b=-c if has_c else None, lb=lb - z, ub=ub - z,
                       max_iter=qp_iterations)
        d = jnp.where(jnp.all(jnp.isfinite(sol.x)), sol.x, -g)
        nu_new = jnp.maximum(nu, 1.1 * jnp.max(jnp.abs(sol.y), initial=0.0) + 1e-6)
        phi0 = merit(z, nu_new)
        # Directional derivative of the merit along d (d satisfies the linearised constraints).
        slope = g @ d - nu_new * jnp.sum(jnp.abs(c))

        def try_step(state):
            alpha, _ = state
            return alpha * 0.5, merit(z + alpha * 0.5 * d, nu_new)

        def bad(state):
            alpha, phi = state
            return (phi > phi0 + 1e-4 * alpha * jnp.minimum(slope, 0.0)) & (alpha > 1e-3)

        alpha, phi = jax.lax.while_loop(bad, try_step, (jnp.asarray(1.0), merit(z + d, nu_new)))
        accepted = phi <= phi0 + 1e-4 * alpha * jnp.minimum(slope, 0.0)
        z_new = jnp.where(accepted, jnp.clip(z + alpha * d, lb, ub), z)
        mu_new = jnp.where(accepted & (alpha == 1.0), mu * 0.3, jnp.where(accepted, mu, mu * 10.0))
        mu_new = jnp.clip(mu_new, 1e-12, 1e6)
        step = jnp.max(jnp.abs(alpha * d), initial=0.0) / (1.0 + jnp.max(jnp.abs(z), initial=0.0))
        done = accepted & (step <= tol) & (violation(z_new) <= tol * (1.0 + jnp.max(jnp.abs(z))))
        # A rejected step with a tiny direction means no progress is possible: stop there.
        done = done | (~accepted & (jnp.max(jnp.abs(d), initial=0.0) <= tol))
        return z_new, nu_new, mu_new, k + 1, step, done

    init = (z0, jnp.asarray(1.0), jnp.asarray(float(damping)), jnp.asarray(0), jnp.asarray(jnp.inf),
            jnp.asarray(False))
    z, nu, mu, k, step, done = jax.lax.while_loop(cond, body, init)
    r = residual(z)
    viol = jnp.maximum(violation(z), jnp.max(jnp.maximum(lb - z, z - ub), initial=0.0))
    return NLPSolution(z=z, cost=0.5 * r @ r, violation=viol, step=step, iterations=k, converged=done)
