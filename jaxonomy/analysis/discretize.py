"""`discretize`: continuous state space to discrete time.

Methods (as `scipy.signal.cont2discrete` and python-control's `c2d`):

| method | discrete system |
|---|---|
| `"zoh"` | exact for inputs held constant over each sample (zero-order hold) |
| `"foh"` | exact for inputs linear between samples (first-order, triangle hold) |
| `"tustin"` / `"bilinear"` | s = 2/dt (z - 1)/(z + 1) |
| `"euler"` / `"forward_euler"` | x[k+1] = x[k] + dt (A x[k] + B u[k]) |
| `"backward_euler"` / `"backward_diff"` | s = (z - 1)/(dt z) |

`discretize_matrices` is traceable (`jax.numpy` and `jax.scipy.linalg.expm`
for JAX inputs), so it can be differentiated with respect to the continuous
matrices; `discretize` itself works on NumPy values.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import scipy.linalg

from ..framework.errors import ParameterError
from .linearize import LinearizedSystem
from .state_space import as_state_space

__all__ = ["discretize", "discretize_matrices", "DISCRETIZATION_METHODS"]

DISCRETIZATION_METHODS = ("zoh", "foh", "tustin", "bilinear", "euler", "forward_euler", "backward_euler",
                          "backward_diff")


def _backend(*values):
    """numpy/scipy for concrete NumPy input (fast, no compilation), jax.numpy otherwise (traceable)."""
    if all(isinstance(v, (np.ndarray, float, int, np.generic)) for v in values):
        return np, scipy.linalg.expm
    return jnp, jsl.expm


def discretize_matrices(A, B, C, D, dt, method: str = "zoh") -> tuple:
    """(Ad, Bd, Cd, Dd) of the continuous (A, B, C, D) sampled every `dt`.

    Traceable: with JAX arrays (or inside `jit`/`grad`) it runs in `jax.numpy`;
    with NumPy arrays it uses NumPy and SciPy.
    """
    xp, expm = _backend(A, B, C, D, dt)
    A, B, C, D = (xp.asarray(M, dtype=xp.float64) for M in (A, B, C, D))
    n, m = A.shape[0], B.shape[1]
    method = method.lower()
    if method == "zoh":
        M = xp.block([[A, B], [xp.zeros((m, n + m))]]) * dt
        E = expm(M)
        return E[:n, :n], E[:n, n:], C, D
    if method == "foh":
        # expm of [[A dt, B dt, 0], [0, 0, I], [0, 0, 0]] holds Phi, Gamma1 and Gamma2 (Franklin & Powell).
        M = xp.block([[A * dt, B * dt, xp.zeros((n, m))],
                      [xp.zeros((m, n + m)), xp.eye(m)],
                      [xp.zeros((m, n + 2 * m))]])
        E = expm(M)
        phi, g1, g2 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
        return phi, g1 - g2 + phi @ g2, C, D + C @ g2
    alphas = {"tustin": 0.5, "bilinear": 0.5, "euler": 0.0, "forward_euler": 0.0, "backward_euler": 1.0,
              "backward_diff": 1.0}
    if method not in alphas:
        raise ParameterError(f"discretize: method={method!r} is not one of {DISCRETIZATION_METHODS}")
    alpha = alphas[method]
    # Generalised bilinear transform (Zhang, Chen & Chen 2007), as scipy.signal.cont2discrete "gbt".
    ima = xp.eye(n) - alpha * dt * A
    Ad = xp.linalg.solve(ima, xp.eye(n) + (1.0 - alpha) * dt * A)
    Bd = xp.linalg.solve(ima, dt * B)
    Cd = xp.linalg.solve(ima.T, C.T).T
    Dd = D + alpha * (C @ Bd)
    return Ad, Bd, Cd, Dd


def discretize(linsys: Any, dt: float, *, method: str = "zoh") -> LinearizedSystem:
    """`linsys` (continuous; anything `as_state_space` reads) sampled every `dt` seconds.

    Returns a `LinearizedSystem` with `dt` set, keeping the labels and the
    operating point of a `LinearizedSystem` input. Raises `ParameterError` for
    an unknown method, a non-positive dt, or a system that is already discrete.

    ```python
    lin_d = discretize(lin, 0.01, method="tustin")
    ```
    """
    dt = float(dt)
    if not dt > 0:
        raise ParameterError(f"discretize: dt={dt!r} must be a positive sample period in seconds")
    ss = as_state_space(linsys)
    if ss.dt is not None:
        raise ParameterError(f"discretize: the system is already discrete (dt={ss.dt}); pass a continuous one")
    if method.lower() not in DISCRETIZATION_METHODS:
        raise ParameterError(f"discretize: method={method!r} is not one of {DISCRETIZATION_METHODS}")
    Ad, Bd, Cd, Dd = (np.asarray(M) for M in discretize_matrices(ss.A, ss.B, ss.C, ss.D, dt, method))
    if isinstance(linsys, LinearizedSystem):
        return dataclasses.replace(linsys, A=Ad, B=Bd, C=Cd, D=Dd, dt=dt)
    return LinearizedSystem(A=Ad, B=Bd, C=Cd, D=Dd, dt=dt)
