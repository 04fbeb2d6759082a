"""A native JAX solver for convex quadratic programs.

```
minimize    0.5 x'P x + q'x
subject to  G x <= h,   A x = b,   lb <= x <= ub
```
The method is a primal-dual interior point method (Mehrotra
predictor-corrector, infeasible start) with dense linear algebra: one
factorisation of the reduced KKT matrix per iteration, reused by the
predictor and the corrector. It converges to about 1e-10 in 10-30
iterations whatever the conditioning of the active set, which is what MPC
needs (an ADMM solver needs hundreds of iterations for the same accuracy).

`solve_qp` is a pure function: it runs under `jax.jit` and `jax.vmap`, and
is differentiable with respect to every problem array by *implicit
differentiation of the KKT conditions* at the solution (a `jax.custom_jvp`
rule, so forward and reverse mode both work); the iterations themselves are
never differentiated. The derivative is exact where the solution is
strictly complementary (each active constraint has a positive multiplier);
at a weakly active constraint it is one of the one-sided derivatives.

Infinite entries of `h`, `lb` and `ub` mean "no constraint" and are masked
out inside the program, so the same compiled program serves problems whose
bounds switch between finite and infinite.

```python
import jax.numpy as jnp
from jaxonomy.optimization import solve_qp

sol = solve_qp(jnp.eye(2), jnp.array([-1.0, -1.0]), lb=jnp.zeros(2), ub=jnp.array([0.5, 2.0]))
sol.x  # [0.5, 1.0]
```
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

__all__ = ["QPSolution", "solve_qp", "inequality_rows"]

_REG = 1e-12  # primal regularisation of the KKT matrix (relative to its scale)
_STEP = 0.99  # fraction to the boundary
_GAP = 1e-3  # the duality gap target, relative to the residual tolerance


class QPSolution(NamedTuple):
    """Result of `solve_qp`.

    - `x`: the primal solution (n,).
    - `z`: multipliers of the inequality rows, `G` rows first, then the
      `lb` rows, then the `ub` rows (all >= 0; 0 for masked rows).
    - `y`: multipliers of `A x = b`.
    - `s`: slacks `h - G x` of the inequality rows.
    - `iterations`, `converged`, `primal_residual`, `dual_residual`, `gap`:
      diagnostics (not differentiated).
    """

    x: jax.Array
    z: jax.Array
    y: jax.Array
    s: jax.Array
    iterations: jax.Array
    converged: jax.Array
    primal_residual: jax.Array
    dual_residual: jax.Array
    gap: jax.Array


def inequality_rows(n: int, G=None, h=None, lb=None, ub=None, dtype=jnp.float64):
    """Stack `G x <= h`, `x >= lb` and `x <= ub` into one `(G, h)` pair.

    Rows with an infinite right-hand side are kept (so shapes stay static)
    but marked inactive in the returned mask.
    """
    rows, rhs = [], []
    if G is not None:
        G = jnp.atleast_2d(jnp.asarray(G, dtype))
        rows.append(G)
        rhs.append(jnp.broadcast_to(jnp.asarray(h, dtype), (G.shape[0],)))
    eye = jnp.eye(n, dtype=dtype)
    if lb is not None:
        rows.append(-eye)
        rhs.append(-jnp.broadcast_to(jnp.asarray(lb, dtype), (n,)))
    if ub is not None:
        rows.append(eye)
        rhs.append(jnp.broadcast_to(jnp.asarray(ub, dtype), (n,)))
    if not rows:
        return jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)
    return jnp.concatenate(rows, axis=0), jnp.concatenate(rhs)


def solve_qp(P, q, G=None, h=None, A=None, b=None, lb=None, ub=None, *, x0=None, max_iter: int = 50,
             tol: float = 1e-9) -> QPSolution:
    """Solve a convex QP by a primal-dual interior point method.

    Takes `P` (n, n) symmetric positive semidefinite, `q` (n,), optional
    inequalities `G` (m, n) / `h` (m,), equalities `A` (p, n) / `b` (p,) and
    bounds `lb`, `ub` (scalars or (n,), +-inf for none). `x0` is an optional
    primal starting point (a warm start; the result does not depend on it
    beyond the tolerance). The returned x satisfies `lb <= x <= ub` exactly;
    other constraints hold to the tolerance. Iterations stop when the scaled primal and dual
    residuals and the duality gap are below `tol`, or after `max_iter`.

    Returns a `QPSolution`. It does not raise on an infeasible or unbounded
    problem (it runs inside compiled code): check `converged`.
    """
    P = jnp.asarray(P, jnp.float64)
    q = jnp.asarray(q, jnp.float64)
    n = q.shape[-1]
    if G is not None and h is None:
        raise ValueError("solve_qp: G was given without h")
    if A is not None and b is None:
        raise ValueError("solve_qp: A was given without b")
    Gs, hs = inequality_rows(n, G, h, lb, ub)
    if A is None:
        A = jnp.zeros((0, n))
        b = jnp.zeros((0,))
    A = jnp.atleast_2d(jnp.asarray(A, jnp.float64))
    b = jnp.broadcast_to(jnp.asarray(b, jnp.float64), (A.shape[0],))
    # Masked rows become 0 <= 1: always satisfied, multiplier driven to 0.
    active = jnp.isfinite(hs)
    Gm = jnp.where(active[:, None], Gs, 0.0)
    hm = jnp.where(active, hs, 1.0)
    if x0 is None:
        x0 = jnp.full((n,), jnp.nan)
    x0 = jax.lax.stop_gradient(jnp.asarray(x0, jnp.float64))
    x, s, z, y, info = _solve_jit(int(max_iter), float(tol), P, q, Gm, hm, A, b, x0)
    # The iterates reach the bounds from an infeasible start (within tol): make lb <= x <= ub exact.
    if lb is not None:
        x = jnp.maximum(x, jnp.asarray(lb, jnp.float64))
    if ub is not None:
        x = jnp.minimum(x, jnp.asarray(ub, jnp.float64))
    return QPSolution(x=x, z=z, y=y, s=s, iterations=info[0].astype(jnp.int32), converged=info[1] > 0.5,
                      primal_residual=info[2], dual_residual=info[3], gap=info[4])


# -- the interior point iterations -------------------------------------------------
def _residuals(P, q, G, h, A, b, x, s, z, y):
    rd = P @ x + q + G.T @ z + A.T @ y
    rp = G @ x + s - h
    re = A @ x - b
    return rd, rp, re


def _kkt_factor(P, G, A, s, z):
    n, p = P.shape[0], A.shape[0]
    # Regularise relative to P, not to H: the barrier term z/s grows without bound near the solution.
    scale = 1.0 + jnp.max(jnp.abs(jnp.diag(P)))
    H = P + (G.T * (z / s)) @ G + _REG * scale * jnp.eye(n)
    if p == 0:
        return ("chol", jsl.cho_factor(H, lower=True))
    K = jnp.block([[H, A.T], [A, -_REG * scale * jnp.eye(p)]])
    return ("lu", jsl.lu_factor(K))


def _kkt_solve(fac, rhs):
    kind, f = fac
    if kind == "chol":
        return jsl.cho_solve(f, rhs)
    return jsl.lu_solve(f, rhs)


def _newton(fac, P, G, A, rd, rp, re, rc, s, z):
    """Direction for residuals (rd, rp, re) and complementarity target rc = s*z - sigma*mu (+ corrector)."""
    n, p = P.shape[0], A.shape[0]
    # dz = (z/s) (G dx + rp) - rc/s ;  ds = -(rc + s dz)/z
    rhs_x = -rd - G.T @ ((z / s) * rp - rc / s)
    sol = _kkt_solve(fac, jnp.concatenate([rhs_x, -re]) if p else rhs_x)
    dx, dy = sol[:n], sol[n:]
    dz = (z / s) * (G @ dx + rp) - rc / s
    ds = -(rc + s * dz) / z
    return dx, ds, dz, dy


def _max_step(v, dv):
    ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


def _initial_point(P, q, G, h, A, b, x0):
    n, m, p = P.shape[0], G.shape[0], A.shape[0]
    # x minimises 0.5 x'Px + q'x + 0.5 |Gx - h|^2 subject to Ax = b (a least-squares start).
    H = P + G.T @ G + _REG * (1.0 + jnp.max(jnp.abs(jnp.diag(P)))) * jnp.eye(n)
    rhs = -q + G.T @ h
    if p:
        K = jnp.block([[H, A.T], [A, -_REG * jnp.eye(p)]])
        sol = jnp.linalg.solve(K, jnp.concatenate([rhs, b]))
        x, y = sol[:n], sol[n:]
    else:
        x, y = jnp.linalg.solve(H, rhs), jnp.zeros((0,))
    x = jnp.where(jnp.all(jnp.isfinite(x0)), x0, x)
    r = h - G @ x
    s = r + jnp.maximum(0.0, 1.0 - jnp.min(r, initial=jnp.inf))
    z = -r + jnp.maximum(0.0, 1.0 + jnp.max(r, initial=-jnp.inf))
    s = jnp.maximum(s, 1e-8)
    z = jnp.maximum(z, 1e-8)
    return x, s, z, y


def _run(max_iter, tol, P, q, G, h, A, b, x0):
    m = G.shape[0]
    x, s, z, y = _initial_point(P, q, G, h, A, b, x0)
    scale_d = 1.0 + jnp.max(jnp.abs(q), initial=0.0)
    scale_p = 1.0 + jnp.maximum(jnp.max(jnp.abs(h), initial=0.0), jnp.max(jnp.abs(b), initial=0.0))

    def measures(x, s, z, y):
        rd, rp, re = _residuals(P, q, G, h, A, b, x, s, z, y)
        pres = jnp.maximum(jnp.max(jnp.abs(rp), initial=0.0), jnp.max(jnp.abs(re), initial=0.0)) / scale_p
        dres = jnp.max(jnp.abs(rd), initial=0.0) / scale_d
        gap = (s @ z) / max(m, 1)
        return pres, dres, gap

    def done(x, s, z, y):
        pres, dres, gap = measures(x, s, z, y)
        # The gap sets the optimality error of x (about m * gap); residuals bottom out near 1e-13.
        return (pres <= tol) & (dres <= tol) & (gap <= _GAP * tol * scale_d)

    def cond(carry):
        x, s, z, y, k = carry
        return (k < max_iter) & ~done(x, s, z, y)

    def body(carry):
        x, s, z, y, k = carry
        rd, rp, re = _residuals(P, q, G, h, A, b, x, s, z, y)
        mu = (s @ z) / m
        fac = _kkt_factor(P, G, A, s, z)
        # Predictor (affine scaling) step.
        dxa, dsa, dza, dya = _newton(fac, P, G, A, rd, rp, re, s * z, s, z)
        alpha = jnp.minimum(_max_step(s, dsa), _max_step(z, dza))
        mu_aff = ((s + alpha * dsa) @ (z + alpha * dza)) / m
        sigma = jnp.clip((mu_aff / mu) ** 3, 0.0, 1.0)
        # Corrector with centring.
        rc = s * z + dsa * dza - sigma * mu
        dx, ds, dz, dy = _newton(fac, P, G, A, rd, rp, re, rc, s, z)
        alpha = jnp.minimum(1.0, _STEP * jnp.minimum(_max_step(s, ds), _max_step(z, dz)))
        ok = jnp.all(jnp.isfinite(dx)) & jnp.all(jnp.isfinite(dz))
        alpha = jnp.where(ok, alpha, 0.0)
        new = (x + alpha * dx, s + alpha * ds, z + alpha * dz, y + alpha * dy)
        new = tuple(jnp.where(ok, a, b_) for a, b_ in zip(new, (x, s, z, y)))
        # A failed step (non-finite direction) ends the loop: nothing would change.
        return (*new, jnp.where(ok, k + 1, max_iter))

    if m == 0:
        # Equality-constrained (or unconstrained) QP: one KKT solve.
        n, p = P.shape[0], A.shape[0]
        scale = 1.0 + jnp.max(jnp.abs(jnp.diag(P)))
        K = jnp.block([[P + _REG * scale * jnp.eye(n), A.T], [A, -_REG * scale * jnp.eye(p)]]) if p else P
        sol = jnp.linalg.solve(K, jnp.concatenate([-q, b]) if p else -q)
        x, y = sol[:n], sol[n:]
        k = jnp.asarray(1)
    else:
        x, s, z, y, k = jax.lax.while_loop(cond, body, (x, s, z, y, jnp.asarray(0)))
    pres, dres, gap = measures(x, s, z, y)
    conv = (pres <= 1e3 * tol) & (dres <= 1e3 * tol) & (gap <= 1e3 * _GAP * tol * scale_d)
    info = jnp.stack([k.astype(jnp.float64), conv.astype(jnp.float64), pres, dres, gap])
    return x, s, z, y, info


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _solve(max_iter, tol, P, q, G, h, A, b, x0):
    return _run(max_iter, tol, P, q, G, h, A, b, x0)


@_solve.defjvp
def _solve_jvp(max_iter, tol, primals, tangents):
    P, q, G, h, A, b, x0 = primals
    dP, dq, dG, dh, dA, db, _ = tangents
    x, s, z, y, info = _run(max_iter, tol, P, q, G, h, A, b, x0)
    n, m, p = x.shape[0], s.shape[0], y.shape[0]
    # Differentiate P x + q + G'z + A'y = 0, z*(G x - h) = 0, A x - b = 0 at the solution.
    # The complementarity rows are scaled by 1/(z + s) so that active and inactive rows are O(1).
    w = 1.0 / (z + s)
    K = jnp.block([
        [P, G.T, A.T],
        [(w * z)[:, None] * G, -jnp.diag(w * s), jnp.zeros((m, p))],
        [A, jnp.zeros((p, m)), jnp.zeros((p, p))],
    ])
    rhs = -jnp.concatenate([
        dP @ x + dq + dG.T @ z + dA.T @ y,
        w * z * (dG @ x - dh),
        dA @ x - db,
    ])
    d = jnp.linalg.solve(K, rhs)
    dx, dz, dy = d[:n], d[n:n + m], d[n + m:]
    ds = dh - dG @ x - G @ dx
    return (x, s, z, y, info), (dx, ds, dz, dy, jnp.zeros_like(info))


# Compiled once per shape, so that calls outside `jax.jit` do not retrace the loop.
_solve_jit = jax.jit(_solve, static_argnums=(0, 1))
