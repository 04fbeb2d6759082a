"""What the Kalman-type filters share: the discrete predict-correct skeleton
(`KalmanFilterBase`), the gain and the Joseph-form covariance update, the
matrix and vector checks of their parameters, and their port docs. The linear
filters (`state_estimators`) and the nonlinear ones (`nonlinear_estimators`)
both build on this module; the sampling convention is in `state_estimators`.
"""

from __future__ import annotations

import abc

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from ..framework.errors import block_label as _label
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import PortDoc

__all__ = ["KalmanFilterBase", "as_matrix", "as_vector", "symmetric", "joseph_update", "kalman_gain",
           "PORTS_IN", "PORT_OUT"]


def as_matrix(label, name, value, rows=None, cols=None, default=None):
    if value is None:
        if default is None:
            raise ParameterError(f"{label}: {name} is required")
        value = default
    M = np.asarray(value, dtype=float)
    if M.ndim == 0:
        M = M * np.eye(rows) if rows is not None and rows == cols else M.reshape(1, 1)
    elif M.ndim == 1:
        M = np.diag(M) if rows is not None and rows == cols and M.size == rows else M.reshape(rows or 1, -1)
    if (rows is not None and M.shape[0] != rows) or (cols is not None and M.shape[1] != cols):
        raise ParameterError(f"{label}: {name} has shape {M.shape}; expected ({rows}, {cols})")
    return M


def as_vector(label, name, value, size, default=0.0):
    v = np.full(size, default, dtype=float) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if v.size != size:
        raise ParameterError(f"{label}: {name} has {v.size} values; expected {size}")
    return v


def symmetric(P):
    return 0.5 * (P + P.T)


def joseph_update(P, K, H, R):
    """Covariance after a correction with gain K, in Joseph form (stays symmetric positive definite)."""
    I_KH = jnp.eye(P.shape[0]) - K @ H
    return symmetric(I_KH @ P @ I_KH.T + K @ R @ K.T)


def kalman_gain(P, H, R):
    S = symmetric(H @ P @ H.T + R)
    return jnp.linalg.solve(S, H @ P.T).T


PORTS_IN = [PortDoc("u", "Input u[n], (m,), sampled at the tick: the input applied over [t[n], t[n+1])."),
             PortDoc("y", "Measurement y[n], (p,).")]
PORT_OUT = [PortDoc("x_hat", "Estimate x_hat[n|n], held over [t[n], t[n+1]).", shape="(n,)")]


# -- the discrete filter skeleton -------------------------------------------------------
class KalmanFilterBase(LeafSystem, abc.ABC):
    """Discrete estimator: inputs (u, y), output x_hat, one predict-correct update every dt.

    Subclasses implement `_predict(t, x, P, u, params) -> (x, P)` and
    `_correct(t, x, P, u, y, params) -> (x, P)`.
    """

    def __init__(self, dt, x_hat_0, P_hat_0, is_feedthrough: bool = True, n: int | None = None, **kwargs):
        super().__init__(**kwargs)
        if not float(dt) > 0:
            raise ParameterError(f"{_label(self)}: dt={dt!r} must be a positive sample period")
        if x_hat_0 is None and n is None:
            raise ParameterError(f"{_label(self)}: x_hat_0 is required")
        n = int(np.size(x_hat_0)) if n is None else int(n)
        x0 = jnp.asarray(as_vector(_label(self), "x_hat_0", x_hat_0, n))
        P0 = jnp.asarray(as_matrix(_label(self), "P_hat_0", P_hat_0, n, n, default=np.eye(n)))
        self.nx = n
        self.declare_static_parameters(dt=float(dt), is_feedthrough=bool(is_feedthrough))
        self.declare_input_port(name="u")
        self.declare_input_port(name="y")
        self.declare_discrete_state(default_value={"x_hat": x0, "P_hat": P0, "x_pred": x0,
                                                   "x_next": x0, "P_next": P0})
        self.declare_periodic_update(self._tick, period=float(dt), offset=0.0)
        key = "x_hat" if is_feedthrough else "x_pred"
        self.declare_output_port(lambda time, state, *inputs, **params: state.discrete_state[key],
                                 name="x_hat", requires_inputs=False)

    def _tick(self, time, state, u, y, **params):
        """Correct x_hat[n|n-1] with y[n], then predict x_hat[n+1|n] with u[n] (the module docstring)."""
        ds = state.discrete_state
        u = jnp.reshape(jnp.asarray(u, jnp.float64), (-1,))
        y = jnp.reshape(jnp.asarray(y, jnp.float64), (-1,))
        x_pred = ds["x_next"]
        x_hat, P_hat = self._correct(time, x_pred, ds["P_next"], u, y, params)
        x_next, P_next = self._predict(time, x_hat, P_hat, u, params)
        return {"x_hat": x_hat, "P_hat": P_hat, "x_pred": x_pred, "x_next": x_next, "P_next": P_next}

    @abc.abstractmethod
    def _predict(self, t, x, P, u, params):
        """(x_hat[n+1|n], P[n+1|n]) from the corrected (x, P) and u[n]."""

    @abc.abstractmethod
    def _correct(self, t, x, P, u, y, params):
        """(x_hat[n|n], P[n|n]) from the prediction (x, P) and the measurement y[n]."""
