"""Gauss-Newton SQP for constrained nonlinear least squares, in JAX.

```
minimize    0.5 |r(z)|^2
subject to  c(z) = 0,   lb <= z <= ub
```
Each iteration linearises r and c (`jax.jacfwd`) and solves, with
`solve_qp`, the QP

```
minimize    0.5 d'(J'J + mu I) d + (J'r)'d
subject to  c + C d = 0,   lb - z <= d <= ub - z
```
When that QP is infeasible (the linearised constraints cannot be met within
the bounds, typical of a far-infeasible start), the step comes from the
elastic QP instead, which replaces `c + C d = 0` by `-t <= c + C d <= t` and
adds `nu sum(t)` to the cost (an S-l1-QP step), so the iteration never
stalls. It then takes a backtracking step on the exact-penalty merit
0.5 |r|^2 + nu |c|_1; nu follows the equality multipliers and grows tenfold
after an elastic step. The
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

_MAX_PENALTY = 1e8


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
                            penalty: float = 1e3, qp_iterations: int = 40) -> NLPSolution:
    """Minimise 0.5 |residual(z)|^2 subject to constraint(z) = 0 and lb <= z <= ub.

    `z0` is the starting point (clipped to the bounds). Stops when the step
    and the constraint violation are below `tol` (scaled by 1 + |z|), or after
    `max_iter` iterations. `penalty` is the initial weight of the l1 penalty
    on the constraints (raised when needed). Returns an `NLPSolution`; does
    not raise.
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
        if has_c:
            sol = solve_qp(H, g, A=Cj, b=-c, lb=lb - z, ub=ub - z, max_iter=qp_iterations)
            ok = sol.converged & jnp.all(jnp.isfinite(sol.x))
            p = c.shape[0]
            # Only when the linearised constraints cannot be met within the bounds: the elastic QP.
            d, t, y = jax.lax.cond(ok, lambda: (sol.x, jnp.zeros(p), sol.y),
                                   lambda: _elastic_step(H, g, Cj, c, lb - z, ub - z, jnp.maximum(nu, penalty),
                                                         qp_iterations))
            nu = jnp.where(ok, jnp.maximum(nu, 1.1 * jnp.max(jnp.abs(y), initial=0.0) + 1e-6),
                           jnp.maximum(nu, penalty))
            nu_next = jnp.where(ok, nu, jnp.minimum(10.0 * nu, _MAX_PENALTY))
            # Directional derivative of the merit along d: the l1 term's linear model is sum |c + C d| = sum t.
            slope = g @ d + nu * (jnp.sum(t) - jnp.sum(jnp.abs(c)))
        else:
            sol = solve_qp(H, g, lb=lb - z, ub=ub - z, max_iter=qp_iterations)
            d = sol.x
            nu_next = nu
            slope = g @ d
        d = jnp.where(jnp.all(jnp.isfinite(d)), d, -g)
        nu_new = nu
        phi0 = merit(z, nu_new)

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
        return z_new, nu_next, mu_new, k + 1, step, done

    init = (z0, jnp.asarray(1.0), jnp.asarray(float(damping)), jnp.asarray(0), jnp.asarray(jnp.inf),
            jnp.asarray(False))
    z, nu, mu, k, step, done = jax.lax.while_loop(cond, body, init)
    r = residual(z)
    viol = jnp.maximum(violation(z), jnp.max(jnp.maximum(lb - z, z - ub), initial=0.0))
    return NLPSolution(z=z, cost=0.5 * r @ r, violation=viol, step=step, iterations=k, converged=done)


def _elastic_step(H, g, C, c, lo, hi, nu, qp_iterations):
    """The SQP step from the elastic QP (always feasible):

    minimise 0.5 d'H d + g'd + nu sum(t)  subject to  -t <= c + C d <= t,  lo <= d <= hi.

    Returns (d, t, y) with y the multipliers of the linearised equalities.
    """
    n, p = H.shape[0], C.shape[0]
    Hx = jax.scipy.linalg.block_diag(H, 1e-9 * jnp.eye(p))
    gx = jnp.concatenate([g, jnp.full((p,), nu)])
    eye = jnp.eye(p)
    G = jnp.block([[C, -eye], [-C, -eye]])
    h = jnp.concatenate([-c, c])
    lb = jnp.concatenate([lo, jnp.zeros(p)])
    ub = jnp.concatenate([hi, jnp.full((p,), jnp.inf)])
    sol = solve_qp(Hx, gx, G, h, lb=lb, ub=ub, max_iter=qp_iterations)
    return sol.x[:n], sol.x[n:], sol.z[:p] - sol.z[p:2 * p]
