"""Variable-order BDF (orders 1-5, numerical differentiation formulas) with a
constant mass matrix, for stiff ODEs and semi-explicit index-1 DAEs.

The method is the quasi-constant step-size NDF of Shampine & Reichelt, "The
MATLAB ODE Suite" (SIAM J. Sci. Comput. 18, 1997): the solution history is a
backward-difference array `D`, rescaled when the step changes; each step solves
`M (psi + d) = c f(t, y_pred + d)` by a simplified Newton iteration with the
iteration matrix `M - c J`. The Jacobian is exact (`jax.jacfwd`) and reused
across steps until Newton fails to converge. With `M` singular, rows of zeros
are algebraic equations `0 = g(y)`.

One `attempt` is one try of one step, so the hybrid loop can stop it at
events like any other solver.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .base import Solver, StepResult, Tolerances, error_norm, initial_step

__all__ = ["BDF"]

MAX_ORDER = 5
NEWTON_MAXITER = 4
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
_UNROLLED_SOLVE = 8  # systems up to this size are solved by written-out substitution

_KAPPA = np.array([0.0, -0.1850, -1 / 9, -0.0823, -0.0415, 0.0])
_GAMMA = np.concatenate([[0.0], np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))])
_ALPHA = (1 - _KAPPA) * _GAMMA
_ERROR_CONST = _KAPPA * _GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)


class BDFState(NamedTuple):
    D: jax.Array  # (MAX_ORDER + 3, n) differences, scaled to step h_D
    order: jax.Array
    h_D: jax.Array
    n_equal: jax.Array
    J: jax.Array
    jac_current: jax.Array
    f0: jax.Array  # derivative at the (re)start, for the initial step size
    lu: jax.Array  # LU factors of M - c J, valid for c == c_lu (c_lu = 0: none yet)
    perm: jax.Array  # their row permutation
    c_lu: jax.Array


def _rescale_matrix(order, factor):
    """R(order, factor) @ U, embedded in a 6x6 identity outside the active block."""
    size = MAX_ORDER + 1
    i = jnp.arange(1, size)[:, None].astype(jnp.float64)
    j = jnp.arange(1, size)[None, :].astype(jnp.float64)

    def r(fac):
        m = jnp.zeros((size, size))
        m = m.at[1:, 1:].set((i - 1 - fac * j) / i)
        m = m.at[0].set(1.0)
        return jnp.cumprod(m, axis=0)

    ru = r(factor) @ r(1.0)
    idx = jnp.arange(size)
    active = (idx[:, None] <= order) & (idx[None, :] <= order)
    return jnp.where(active, ru, jnp.eye(size))


def _change_D(D, order, factor):
    ru = _rescale_matrix(order, factor)
    head = ru.T @ D[: MAX_ORDER + 1]
    return D.at[: MAX_ORDER + 1].set(head)


def _lu_solve(factors, b):
    """Solve (P^T L U) x = b from `jax.lax.linalg.lu`'s factors and permutation.
    `jax.scipy.linalg.lu_solve` turns LAPACK's pivots into the permutation on
    every call, in a loop of n iterations (some 8 kernels each, per Newton
    iteration); the permutation is kept with the factors instead."""
    lu, perm = factors
    n = b.shape[0]
    if n <= _UNROLLED_SOLVE:
        # Substitution written out for a small system: scalar operations that XLA
        # fuses with the rest of the Newton iteration (two triangular-solve calls
        # were 2 of its 21 kernels, and kept the rest from fusing).
        x = [b[perm[i]] for i in range(n)]
        for i in range(n):
            x[i] = x[i] - sum((lu[i, j] * x[j] for j in range(i)), jnp.zeros((), b.dtype))
        for i in reversed(range(n)):
            x[i] = (x[i] - sum((lu[i, j] * x[j] for j in range(i + 1, n)), jnp.zeros((), b.dtype))) / lu[i, i]
        return jnp.stack(x) if n else b
    x = b[perm][:, None]
    x = jax.lax.linalg.triangular_solve(lu, x, left_side=True, lower=True, unit_diagonal=True)
    x = jax.lax.linalg.triangular_solve(lu, x, left_side=True, lower=False)
    return x[:, 0]


class BDF(Solver):
    name = "bdf"
    order = 5
    adaptive = True
    fsal = False

    def __init__(self, mass_matrix=None, fixed_newton: bool = False):
        self.mass = None if mass_matrix is None else np.asarray(mass_matrix, dtype=float)
        # Reverse mode needs loops of a fixed trip count: Newton then runs its
        # NEWTON_MAXITER iterations and masks those after it stops. Elsewhere it
        # stops when it converges (2.8 iterations a step on Van der Pol mu=1000).
        self.fixed_newton = fixed_newton

    def _M(self, n):
        return jnp.eye(n) if self.mass is None else jnp.asarray(self.mass)

    def init(self, rhs, t0, x0):
        n = x0.shape[0]
        f0 = rhs(t0, x0)
        if self.mass is not None:
            # Consistent derivative of the differential part; algebraic rows get 0.
            f0 = jnp.asarray(np.linalg.pinv(self.mass)) @ f0
        D = jnp.zeros((MAX_ORDER + 3, n)).at[0].set(x0).at[1].set(f0)  # scaled to h = 1
        J = jax.jacfwd(lambda y: rhs(t0, y))(x0) if n else jnp.zeros((0, 0))
        return BDFState(D=D, order=jnp.asarray(1), h_D=jnp.asarray(1.0), n_equal=jnp.asarray(0), J=J,
                        jac_current=jnp.asarray(True), f0=f0, lu=jnp.zeros((n, n)), perm=jnp.arange(n, dtype=jnp.int32),
                        c_lu=jnp.asarray(0.0))

    def initial_h(self, rhs, t0, x0, aux: BDFState, tol: Tolerances):
        return initial_step(rhs, t0, x0, aux.f0, 1, tol)

    def attempt(self, rhs, t, x, h, s: BDFState, tol: Tolerances) -> StepResult:
        n = x.shape[0]
        M = self._M(n)
        order = s.order
        # Bring the difference array to the step size asked for.
        # Step-size control is constant to autodiff (as in every solver here): the size
        # the history was kept at, and below the growth and shrink factors, carry no
        # derivative; through them it would follow the error estimate's power laws, not
        # the ODE. The step asked for may carry one (an event's re-step of theta*h).
        rescale = h != s.h_D
        D = jnp.where(rescale, _change_D(s.D, order, h / jax.lax.stop_gradient(s.h_D)), s.D)
        n_equal = jnp.where(rescale, 0, s.n_equal)
        t_new = t + h
        mask = (jnp.arange(MAX_ORDER + 3) <= order)[:, None]
        y_pred = jnp.sum(jnp.where(mask, D, 0.0), axis=0)
        scale = tol.atol + tol.rtol * jnp.abs(y_pred)
        gamma = jnp.asarray(_GAMMA)
        alpha = jnp.asarray(_ALPHA)[order]
        kmask = (jnp.arange(1, MAX_ORDER + 3) <= order)
        psi = jnp.sum(jnp.where(kmask[:, None], D[1:] * jnp.concatenate([gamma[1:], jnp.zeros(2)])[:, None], 0.0),
                      axis=0) / alpha
        c = h / alpha
        newton_tol = max(10 * np.finfo(float).eps / tol.rtol, min(0.03, tol.rtol ** 0.5))

        def factor(J):
            lu, _, perm = jax.lax.linalg.lu(M - c * J)
            return lu, perm

        def newton(lu):

            def body(k, carry):
                y, d, dy_norm_old, done, converged, n_iter = carry[:6]
                f = rhs(t_new, y)
                finite = jnp.all(jnp.isfinite(f))
                dy = _lu_solve(lu, c * f - M @ (psi + d))
                dy_norm = jnp.sqrt(jnp.mean((dy / scale) ** 2))
                rate = jnp.where(dy_norm_old > 0, dy_norm / jnp.where(dy_norm_old > 0, dy_norm_old, 1.0), jnp.nan)
                has_rate = dy_norm_old > 0
                diverging = has_rate & ((rate >= 1) | (rate ** (NEWTON_MAXITER - k) / (1 - rate) * dy_norm
                                                        > newton_tol))
                stop = done | ~finite | diverging
                y_n = jnp.where(stop, y, y + dy)
                d_n = jnp.where(stop, d, d + dy)
                conv = ~stop & ((dy_norm == 0) | (has_rate & (rate / (1 - rate) * dy_norm < newton_tol)))
                return (y_n, d_n, jnp.where(stop, dy_norm_old, dy_norm), stop | conv, converged | conv,
                        jnp.where(done, n_iter, k + 1))

            init = (y_pred, jnp.zeros_like(y_pred), jnp.asarray(-1.0), jnp.asarray(False), jnp.asarray(False),
                    jnp.asarray(0))
            if self.fixed_newton:
                y, d, _, _, converged, n_iter = jax.lax.fori_loop(0, NEWTON_MAXITER, body, init)
            else:
                # The iteration count k rides in the carry; the body is the same.
                y, d, _, _, converged, n_iter, _ = jax.lax.while_loop(
                    lambda cr: ~cr[3] & (cr[6] < NEWTON_MAXITER),
                    lambda cr: body(cr[6], cr) + (cr[6] + 1,), init + (jnp.asarray(0),))
            return converged, n_iter, y, d

        # The iteration matrix is factored again only when c (the step size over the
        # order's alpha) or the Jacobian changed: the quasi-constant step keeps c for
        # order + 1 steps at least, and the factoring is O(n^3).
        lu = jax.lax.cond(c == s.c_lu, lambda: (s.lu, s.perm), lambda: factor(s.J))
        converged, n_iter, y_new, d = newton(lu)

        def retry(_):
            J_new = jax.jacfwd(lambda y: rhs(t_new, y))(y_pred)
            lu_new = factor(J_new)
            conv2, n2, y2, d2 = newton(lu_new)
            return conv2, n2, y2, d2, J_new, jnp.asarray(True), lu_new

        def keep(_):
            return converged, n_iter, y_new, d, s.J, s.jac_current, lu

        converged, n_iter, y_new, d, J, jac_current, lu = jax.lax.cond(
            ~converged & ~s.jac_current, retry, keep, None)

        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
        err_const = jnp.asarray(_ERROR_CONST)
        en = error_norm(err_const[order] * d, y_new, y_new, tol)
        en = jnp.where(converged, en, jnp.inf)
        accepted = converged & (en <= 1.0)
        failed = converged & ~jnp.isfinite(en)

        # Rejected: shrink (halve when Newton failed).
        reject_factor = jax.lax.stop_gradient(
            jnp.where(converged, jnp.maximum(MIN_FACTOR, safety * en ** (-1.0 / (order + 1))), 0.5))
        D_rej = _change_D(D, order, reject_factor)
        h_rej = h * reject_factor

        # Accepted: update the differences.
        D_acc = D.at[order + 2].set(d - D[order + 1]).at[order + 1].set(d)

        def accumulate(i, Dc):
            k = MAX_ORDER - i  # from MAX_ORDER down to 0
            return jnp.where(k <= order, Dc.at[k].add(Dc[k + 1]), Dc)

        D_acc = jax.lax.fori_loop(0, MAX_ORDER + 1, accumulate, D_acc)
        n_equal_acc = n_equal + 1
        scale_new = tol.atol + tol.rtol * jnp.abs(y_new)
        # Order selection after order + 1 steps of equal size.
        e_m = jnp.where(order > 1, jnp.sqrt(jnp.mean((err_const[order - 1] * D_acc[order] / scale_new) ** 2)),
                        jnp.inf)
        e_p = jnp.where(order < MAX_ORDER,
                        jnp.sqrt(jnp.mean((err_const[jnp.minimum(order + 1, MAX_ORDER)]
                                           * D_acc[jnp.minimum(order + 2, MAX_ORDER + 2)] / scale_new) ** 2)),
                        jnp.inf)
        norms = jnp.stack([e_m, en, e_p])
        expo = -1.0 / (order + jnp.arange(3))
        factors = jnp.where(norms == 0, MAX_FACTOR, jnp.power(jnp.maximum(norms, 1e-300), expo))
        factors = jnp.where(jnp.isfinite(norms), factors, 0.0)
        change = n_equal_acc >= order + 1
        delta = jnp.argmax(factors) - 1
        new_order = jnp.where(change, jnp.clip(order + delta, 1, MAX_ORDER), order)
        grow = jax.lax.stop_gradient(jnp.minimum(MAX_FACTOR, safety * jnp.max(factors)))
        h_acc = jnp.where(change, h * grow, h)
        n_equal_acc = jnp.where(change, 0, n_equal_acc)
        # The dense output is the polynomial of this step: its differences before they
        # are rescaled for the next step's size and order.
        dense = (D_acc, order, h)
        D_acc = jnp.where(change, _change_D(D_acc, new_order, grow), D_acc)

        D_out = jnp.where(accepted, D_acc, D_rej)
        h_next = jnp.where(accepted, h_acc, h_rej)
        aux = BDFState(
            D=D_out, order=jnp.where(accepted, new_order, order), h_D=h_next,
            n_equal=jnp.where(accepted, n_equal_acc, 0), J=J,
            jac_current=jnp.where(accepted, False, jac_current), f0=s.f0, lu=lu[0], perm=lu[1], c_lu=c,
        )
        return StepResult(accepted, y_new, h_next, dense, aux, failed)

    @staticmethod
    def interpolate(dense, theta):
        D, order, h = dense
        k = jnp.arange(MAX_ORDER)
        x = (theta - 1 + k) / (1 + k)
        x = jnp.where(k < order, x, 0.0)
        p = jnp.cumprod(x)
        return D[0] + p @ D[1: MAX_ORDER + 1]
