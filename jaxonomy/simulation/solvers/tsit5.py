"""Tsitouras 5(4) with FSAL and its 4th-order dense output.

Coefficients from Ch. Tsitouras, "Runge-Kutta pairs of order 5(4) satisfying
only the first column simplifying assumption", Computers & Mathematics with
Applications 62 (2011) 770-775, to double precision. The dense output's
weights b_i(theta) are the paper's, expanded in powers of theta.
"""

from __future__ import annotations

from .explicit_rk import EmbeddedRK

__all__ = ["Tsit5"]

# Dense output: b_i(theta) = sum_p W[p][i] theta^p for p = 2, 3, 4; b_1 has the
# extra term theta (the weights of each power sum to zero, and those of theta to 1).
_W2 = (-2.763706197274826, 0.1317, 3.9302962368947516, -12.411077166933676, 37.50931341651104,
       -27.896526289197286, 1.5)
_W3 = (2.9132554618219126, -0.2234, -5.941033872131505, 30.33818863028232, -88.1789048947664,
       65.09189467479366, -4.0)
_W4 = (-1.0530884977290216, 0.1017, 2.490627285651253, -16.548102889244902, 47.37952196281928,
       -34.87065786149661, 2.5)


class Tsit5(EmbeddedRK):
    name = "tsit5"
    C = (0.0, 0.161, 0.327, 0.9, 0.9800255409045097, 1.0, 1.0)
    A = (
        (),
        (0.161,),
        (-0.008480655492356989, 0.335480655492357),
        (2.8971530571054935, -6.359448489975075, 4.3622954328695815),
        (5.325864828439257, -11.748883564062828, 7.4955393428898365, -0.09249506636175525),
        (5.86145544294642, -12.92096931784711, 8.159367898576159, -0.071584973281401, -0.028269050394068383),
        (0.09646076681806523, 0.01, 0.4798896504144996, 1.379008574103742, -3.290069515436081,
         2.324710524099774),
    )
    E = (0.0017800110522257773, 0.0008164344596567463, -0.007880878010261994, 0.1447110071732629,
         -0.5823571654525552, 0.45808210592918686, -0.015151515151515152)

    def dense(self, x, x1, h, ks):
        k1 = ks[0]
        # x(theta) = x + theta h k1 + sum_p theta^p h sum_{i>1} W[p][i] (k_i - k1)
        return (x, h * k1) + tuple(h * sum(w * (k - k1) for w, k in zip(ws[1:], ks[1:])) for ws in (_W2, _W3, _W4))

    @staticmethod
    def interpolate(dense, theta):
        x, a1, a2, a3, a4 = dense
        return x + theta * (a1 + theta * (a2 + theta * (a3 + theta * a4)))
