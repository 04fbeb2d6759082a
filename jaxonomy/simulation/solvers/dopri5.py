"""Dormand-Prince 5(4) with FSAL and Hairer's 4th-order dense output.

Coefficients from Dormand & Prince (1980) and the continuous extension of
Hairer, Norsett & Wanner, Solving ODEs I (DOPRI5's CONTD5).
"""

from __future__ import annotations

import jax.numpy as jnp

from .base import StepResult, Tolerances, error_norm, initial_step

__all__ = ["Dopri5"]

_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
# b - b_hat: the embedded error estimate.
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
# Dense output (CONTD5).
_D = (-12715105075 / 11282082432, 0.0, 87487479700 / 32700410799, -10690763975 / 1880347072,
      701980252875 / 199316789632, -1453857185 / 822651844, 69997945 / 29380423)


class Dopri5:
    name = "dopri5"
    order = 5
    adaptive = True
    fsal = True

    def init(self, rhs, t0, x0):
        # (FSAL derivative, last accepted error norm)
        return (rhs(t0, x0), jnp.asarray(1e-4))

    def initial_h(self, rhs, t0, x0, aux, tol: Tolerances):
        return initial_step(rhs, t0, x0, aux[0], self.order, tol)

    def attempt(self, rhs, t, x, h, aux, tol: Tolerances) -> StepResult:
        k1, err_prev = aux
        ks = [k1]
        # Every weighted sum is taken over k_j - k1 (the weights of a stage sum to its
        # c, those of the error estimate and the dense output to zero), so a derivative
        # that stays constant over the step is integrated without rounding in the
        # weights: a falling body's velocity is exact, and its bounces stay at rounding
        # level however long the steps.
        for s in range(1, 7):
            incr = _C[s] * k1 + sum(a * (k - k1) for a, k in zip(_A[s][1:], ks[1:]) if a != 0.0)
            xs = x + h * incr
            ks.append(rhs(t + _C[s] * h, xs))
        x1 = xs  # stage 7 is evaluated at the 5th-order solution (FSAL)
        err = h * sum(e * (k - k1) for e, k in zip(_E[1:], ks[1:]) if e != 0.0)
        en = error_norm(err, x, x1, tol)
        failed = ~jnp.isfinite(en)
        accepted = (en <= 1.0) & ~failed
        # PI step-size control (Hairer's DOPRI5: beta = 0.04), fewer rejections than pure I
        # control: factor = 0.9 en^(-0.2 + 0.75 beta) en_prev^beta after an accepted step,
        # 0.9 en^-0.2 after a rejected one. Two logs and one exp, in one kernel: a batch
        # pays per element for each power, a single run per kernel.
        en_safe = jnp.maximum(en, 1e-10)
        log_en = jnp.log(en_safe)
        exponent = jnp.where(accepted, (-0.2 + 0.75 * 0.04) * log_en + 0.04 * jnp.log(err_prev), -0.2 * log_en)
        factor = jnp.clip(0.9 * jnp.exp(exponent), 0.2, jnp.where(accepted, 10.0, 1.0))
        h_next = jnp.where(failed, h * 0.25, h * factor)
        ydiff = x1 - x
        bspl = h * ks[0] - ydiff
        dense = (x, ydiff, bspl, ydiff - h * ks[6] - bspl, h * sum(d * (k - k1) for d, k in zip(_D[1:], ks[1:]) if d != 0.0))
        aux_next = (jnp.where(accepted, ks[6], k1), jnp.where(accepted, en_safe, err_prev))
        return StepResult(accepted, x1, h_next, dense, aux_next, failed)

    @staticmethod
    def interpolate(dense, theta):
        r1, r2, r3, r4, r5 = dense
        return r1 + theta * (r2 + (1 - theta) * (r3 + theta * (r4 + (1 - theta) * r5)))
