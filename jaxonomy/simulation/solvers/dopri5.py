"""Dormand-Prince 5(4) with FSAL and Hairer's 4th-order dense output.

Coefficients from Dormand & Prince (1980) and the continuous extension of
Hairer, Norsett & Wanner, Solving ODEs I (DOPRI5's CONTD5).
"""

from __future__ import annotations

from .explicit_rk import EmbeddedRK

__all__ = ["Dopri5"]

# Dense output (CONTD5).
_D = (-12715105075 / 11282082432, 0.0, 87487479700 / 32700410799, -10690763975 / 1880347072,
      701980252875 / 199316789632, -1453857185 / 822651844, 69997945 / 29380423)


class Dopri5(EmbeddedRK):
    name = "dopri5"
    C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
    A = (
        (),
        (1 / 5,),
        (3 / 40, 9 / 40),
        (44 / 45, -56 / 15, 32 / 9),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
        (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
    )
    E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)

    def dense(self, x, x1, h, ks):
        k1 = ks[0]
        ydiff = x1 - x
        bspl = h * k1 - ydiff
        return (x, ydiff, bspl, ydiff - h * ks[6] - bspl, h * sum(d * (k - k1) for d, k in zip(_D[1:], ks[1:]) if d != 0.0))

    @staticmethod
    def interpolate(dense, theta):
        r1, r2, r3, r4, r5 = dense
        return r1 + theta * (r2 + (1 - theta) * (r3 + theta * (r4 + (1 - theta) * r5)))
