"""State estimators: Kalman filters (linear, steady-state, extended, unscented),
recursive least squares and the Luenberger observer. The nonlinear filters
(EKF, UKF, augmented-state EKF) live in `nonlinear_estimators` and are
re-exported here.

Timing of the discrete filters (period `dt`, first update at t0). Inputs are
(0) u and (1) y; the output is x_hat. The sampling convention is the one of
docs/architecture.md ("Which input sample an update sees"):
- At t[n] the filter reads u[n] = u(t[n]) and y[n] = y(t[n]), the values the
  inputs have at the tick (a source is sampled at t[n]).
- The update corrects the prediction x_hat[n|n-1] with y[n] (the feedthrough
  term D u[n] uses u[n]), then predicts x_hat[n+1|n] = F(x_hat[n|n], u[n]):
  u[n] is the input applied over [t[n], t[n+1]). This is the textbook
  recursion x[n|n] = x[n|n-1] + K_n (y[n] - C x[n|n-1] - D u[n]),
  x[n+1|n] = A x[n|n] + B u[n]. At the first sample x_hat_0 and P_hat_0 are
  the prior x_hat[0|-1], P[0|-1] of x(t0).
- The corrected estimate x_hat[n|n] is the output over [t[n], t[n+1]); it
  does not depend on the inputs directly, so filters never close algebraic
  loops.

Each measurement is used exactly once. The discrete state is a dict
(`x_hat`, `P_hat`: x_hat[n|n] and its covariance; `x_pred`: x_hat[n|n-1];
`x_next`, `P_next`: the prediction x_hat[n+1|n] the next sample corrects).

Noise models: the process noise enters as x[n+1] = F(x[n], u[n]) + G w[n] with
Cov(w) = Q; measurements are y = h(x, u) + v with Cov(v) = R. G=None means
G = B: the noise enters through the input channel and Q is (m, m), the
convention of Jaxonomy 3.1 and of python-control's `lqe` (a filter without
inputs, B of shape (n, 0), takes G = I). For the
`for_continuous_plant` constructors, `discretized_noise=False` takes G and Q
as the discrete model above, and `discretized_noise=True` takes Q as the
intensity of continuous white noise in x' = f(x, u) + G w and discretises it
(Van Loan for 'zoh', G Q G' dt for 'euler').
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import scipy.linalg

from ..analysis.discretize import discretize_matrices
from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..optimization.plant import linearize_plant
from .kalman import (PORT_OUT, PORTS_IN, KalmanFilterBase, as_matrix, as_vector, joseph_update,
                     kalman_gain, symmetric)
from ..framework.errors import block_label as _label

__all__ = [
    "KalmanFilterBase",
    "KalmanFilter",
    "InfiniteHorizonKalmanFilter",
    "ContinuousTimeInfiniteHorizonKalmanFilter",
    "ExtendedKalmanFilter",
    "UnscentedKalmanFilter",
    "AugmentedStateEKF",
    "RecursiveLeastSquares",
    "Luenberger",
    "steady_state_kalman_gain",
]

_DISCRETE_METHODS = ("euler", "zoh")


def _noise_discretisation(A, G, Q, dt, method, discretized_noise):
    """(G_d, Q_d) of the discrete process noise (see the module docstring)."""
    if not discretized_noise:
        return G, Q
    n = A.shape[0]
    W = G @ Q @ G.T
    if method == "euler":
        return np.eye(n), W * dt
    # Van Loan: expm([[-A, W], [0, A']] dt) = [[., M12], [0, M22]]; Q_d = M22' M12.
    M = scipy.linalg.expm(np.block([[-A, W], [np.zeros((n, n)), A.T]]) * dt)
    Qd = M[n:, n:].T @ M[:n, n:]
    return np.eye(n), symmetric(Qd)


class _LinearModel:
    """x[n+1] = x_eq + A (x - x_eq) + B (u - u_eq) + c,  y = y_eq + C (x - x_eq) + D (u - u_eq)."""

    def _declare_model(self, label, A, B, C, D, G, Q, R, x_eq=None, u_eq=None, y_eq=None, c=None):
        A = as_matrix(label, "A", A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParameterError(f"{label}: A has shape {A.shape}; it must be square")
        B = as_matrix(label, "B", B, n, None, default=np.zeros((n, 0)))
        m = B.shape[1]
        C = as_matrix(label, "C", C, None, n, default=np.eye(n))
        p = C.shape[0]
        D = as_matrix(label, "D", D, p, m, default=np.zeros((p, m)))
        G = as_matrix(label, "G", G, n, None, default=_noise_input(B))
        Q = as_matrix(label, "Q", Q, G.shape[1], G.shape[1], default=np.eye(G.shape[1]))
        R = as_matrix(label, "R", R, p, p, default=np.eye(p))
        self.n, self.m, self.p = n, m, p
        for name, value in zip("ABCDGQR", (A, B, C, D, G, Q, R)):
            self.declare_dynamic_parameter(name, value)
        self._offsets = any(v is not None for v in (x_eq, u_eq, y_eq, c))
        if self._offsets:
            self.declare_dynamic_parameter("x_eq", as_vector(label, "x_eq", x_eq, n))
            self.declare_dynamic_parameter("u_eq", as_vector(label, "u_eq", u_eq, m))
            self.declare_dynamic_parameter("y_eq", as_vector(label, "y_eq", y_eq, p))
            self.declare_dynamic_parameter("c", as_vector(label, "c", c, n))
        return A, B, C, D, G, Q, R

    def _deviations(self, x, u, params):
        u = u[: self.m] if self.m else jnp.zeros((0,))
        if not self._offsets:
            return x, u
        return x - params["x_eq"], u - params["u_eq"]

    def _propagate(self, x, u, params):
        dx, du = self._deviations(x, u, params)
        out = params["A"] @ dx + params["B"] @ du
        return out + params["x_eq"] + params["c"] if self._offsets else out

    def _innovation(self, x, u, y, params):
        dx, du = self._deviations(x, u, params)
        y_hat = params["C"] @ dx + params["D"] @ du
        return y - (y_hat + params["y_eq"] if self._offsets else y_hat)


def _noise_input(B) -> np.ndarray:
    """The default process-noise input matrix: B (noise through the input channel), or I without inputs."""
    B = np.asarray(B, dtype=float)
    return B.copy() if B.shape[1] else np.eye(B.shape[0])


def _continuous_model(label, plant, x_eq, u_eq, dt, G, Q, method, discretized_noise):
    """Discretised linearisation of `plant` at (x_eq, u_eq): (Ad, Bd, C, D, Gd, Qd, y_eq, c).

    c is the drift f(x_eq, u_eq) held over one sample (zero at an equilibrium).
    """
    if method not in _DISCRETE_METHODS:
        raise ParameterError(f"{label}: discretization_method={method!r} is not one of {_DISCRETE_METHODS}")
    A, B, C, D, f0, y0 = linearize_plant(plant, x_eq, u_eq)
    n, m = B.shape
    cols = np.hstack([B, f0.reshape(n, 1)])
    Ad, Bc, _, _ = discretize_matrices(A, cols, np.zeros((1, n)), np.zeros((1, m + 1)), dt, method)
    Ad, Bc = np.asarray(Ad), np.asarray(Bc)
    # G=None: the input channel, continuous B for continuous noise, the discretised B for discrete noise.
    G = _noise_input(B if discretized_noise else Bc[:, :m]) if G is None else as_matrix(label, "G", G, n, None)
    Q = np.eye(G.shape[1]) if Q is None else as_matrix(label, "Q", Q, G.shape[1], G.shape[1])
    Gd, Qd = _noise_discretisation(A, G, Q, dt, method, discretized_noise)
    return Ad, Bc[:, :m], C, D, Gd, Qd, y0, Bc[:, m]


def _operating_point(plant_model, x_eq, u_eq, x_hat_0):
    """Keyword arguments that put a linear filter in absolute coordinates, and its x_hat_0."""
    Ad, Bd, C, D, Gd, Qd, y0, c = plant_model
    n, m = Bd.shape
    x_eq = np.asarray(x_eq, dtype=float).reshape(n)
    u_eq = np.atleast_1d(np.asarray(0.0 if u_eq is None else u_eq, dtype=float)).reshape(m)
    return {"x_eq": x_eq, "u_eq": u_eq, "y_eq": y0, "c": c}, (x_eq if x_hat_0 is None else x_hat_0)


_LINEAR_DOCS = {
    "dt": ParamDoc("Sample period.", unit="s"),
    "A": ParamDoc("Discrete state matrix, (n, n).", type="array"),
    "B": ParamDoc("Input matrix, (n, m); None for no input (the u port is then ignored).", type="array"),
    "C": ParamDoc("Output matrix, (p, n); identity when None.", type="array"),
    "D": ParamDoc("Feedthrough matrix, (p, m); zeros when None.", type="array"),
    "G": ParamDoc("Process-noise input matrix, (n, q); B when None (noise through the input channel; "
                  "identity without inputs).", type="array"),
    "Q": ParamDoc("Process-noise covariance Cov(w), (q, q) with q = G's columns (m when G is None); "
                  "identity when None.", type="array"),
    "R": ParamDoc("Measurement-noise covariance Cov(v), (p, p); identity when None.", type="array"),
    "x_hat_0": ParamDoc("Prior mean of x(t0), (n,); zeros when None.", type="array"),
}
_OFFSET_DOCS = {
    "x_eq": ParamDoc("Operating-point state (absolute coordinates); set by global_filter_for_continuous_plant.",
                     type="array"),
    "u_eq": ParamDoc("Operating-point input.", type="array"),
    "y_eq": ParamDoc("Operating-point output.", type="array"),
    "c": ParamDoc("Constant drift of the discrete model per sample (zero at an equilibrium).", type="array"),
}



@block_info(
    category="estimation",
    summary="Discrete Kalman filter for x[n+1] = A x + B u + G w, y = C x + D u + v.",
    description=(
        "The time-varying (finite-horizon) Kalman filter. Every dt it corrects the prediction x_hat[n|n-1] with "
        "the measurement y[n] (Joseph-form covariance update), outputs x_hat[n|n] until the next sample, and "
        "predicts x_hat[n+1|n] = A x_hat[n|n] + B u[n] with the input u[n] sampled at the tick. x_hat_0 and "
        "P_hat_0 are the prior of x(t0). The matrices are dynamic parameters. KalmanFilter.for_continuous_plant linearises "
        "and discretises a continuous plant (deviation coordinates); global_filter_for_continuous_plant does "
        "the same in absolute coordinates."
    ),
    parameters={**_LINEAR_DOCS, **_OFFSET_DOCS,
                "P_hat_0": ParamDoc("Prior covariance of x(t0), (n, n); identity when None.", type="array")},
    inputs=PORTS_IN,
    outputs=PORT_OUT,
    example="KalmanFilter(dt=0.1, A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.0], [0.1]], C=[[1.0, 0.0]], Q=[[0.01]], "
            "G=[[0.0], [1.0]], R=[[0.1]])",
    example_args={"dt": 0.1, "A": [[1.0]], "B": [[0.1]]},
)
class KalmanFilter(KalmanFilterBase, _LinearModel):
    def __init__(self, dt, A, B, C=None, D=None, G=None, Q=None, R=None, x_hat_0=None, P_hat_0=None, *,
                 x_eq=None, u_eq=None, y_eq=None, c=None, **kwargs):
        n = np.atleast_2d(np.asarray(A, dtype=float)).shape[0]
        super().__init__(dt, x_hat_0, P_hat_0, n=n, **kwargs)
        self._declare_model(_label(self), A, B, C, D, G, Q, R, x_eq, u_eq, y_eq, c)

    def _predict(self, t, x, P, u, params):
        A, G = params["A"], params["G"]
        return self._propagate(x, u, params), symmetric(A @ P @ A.T + G @ params["Q"] @ G.T)

    def _correct(self, t, x, P, u, y, params):
        C, R = params["C"], params["R"]
        K = kalman_gain(P, C, R)
        return x + K @ self._innovation(x, u, y, params), joseph_update(P, K, C, R)

    @classmethod
    def for_continuous_plant(cls, plant, x_eq, u_eq, dt, Q=None, R=None, G=None, x_hat_bar_0=None,
                             P_hat_bar_0=None, discretization_method="euler", discretized_noise=False, **kwargs):
        """A filter for `plant` linearised at (x_eq, u_eq), in deviation coordinates.

        Its inputs are u - u_eq and y - y_eq and it estimates x - x_eq
        (`x_hat_bar_0` is the prior mean of that deviation). `Q`, `G` follow
        the noise model of the module docstring; `R` is the discrete
        measurement covariance. The plant must have one input port (u, as a
        vector); its output port 0 is the measurement.
        """
        Ad, Bd, C, D, Gd, Qd, _, _ = _continuous_model(cls.__name__, plant, x_eq, u_eq, dt, G, Q,
                                                       discretization_method, discretized_noise)
        return cls(dt, Ad, Bd, C, D, Gd, Qd, R, x_hat_bar_0, P_hat_bar_0, **kwargs)

    @classmethod
    def global_filter_for_continuous_plant(cls, plant, x_eq, u_eq, dt, Q=None, R=None, G=None, x_hat_0=None,
                                           P_hat_0=None, discretization_method="euler", discretized_noise=False,
                                           **kwargs):
        """As `for_continuous_plant`, in absolute coordinates: inputs u and y, output x_hat.

        The model is the linearisation about (x_eq, u_eq) with its offsets,
        x[n+1] = x_eq + Ad (x - x_eq) + Bd (u - u_eq) + c (c is the drift
        f(x_eq, u_eq) held over a sample, zero at an equilibrium), and
        y = y_eq + C (x - x_eq) + D (u - u_eq). `x_hat_0` defaults to x_eq.
        """
        model = _continuous_model(cls.__name__, plant, x_eq, u_eq, dt, G, Q, discretization_method,
                                  discretized_noise)
        offsets, x_hat_0 = _operating_point(model, x_eq, u_eq, x_hat_0)
        Ad, Bd, C, D, Gd, Qd, _, _ = model
        return cls(dt, Ad, Bd, C, D, Gd, Qd, R, x_hat_0, P_hat_0, **offsets, **kwargs)


def steady_state_kalman_gain(A, C, G, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the steady-state filter: P = lim P[n|n-1] from the DARE, K = P C'(C P C' + R)^-1.

    K is the gain of the correction x_hat[n|n] = x_hat[n|n-1] + K (y - C x_hat[n|n-1]);
    python-control's `dlqe` returns the predictor gain A K.
    """
    A, C, G, Q, R = (np.asarray(M, dtype=float) for M in (A, C, G, Q, R))
    P = scipy.linalg.solve_discrete_are(A.T, C.T, G @ Q @ G.T, R)
    K = np.linalg.solve(C @ P @ C.T + R, C @ P).T
    return K, symmetric(P)


@block_info(
    category="estimation",
    summary="Steady-state discrete Kalman filter (gain from the DARE).",
    description=(
        "The standard infinite-horizon Kalman filter: the gain K = P C'(C P C' + R)^-1 with P the stabilising "
        "solution of the discrete algebraic Riccati equation P = A P A' - A P C'(C P C' + R)^-1 C P A' + G Q G'. "
        "Every dt: x_hat[n|n] = x_pred + K (y[n] - C x_pred - D u[n]), then x_pred = A x_hat[n|n] + B u[n] for the "
        "next sample (u[n], y[n] sampled at the tick); each measurement is used once. K is computed at construction and stored as the dynamic parameter 'K'."
    ),
    parameters={**_LINEAR_DOCS, **_OFFSET_DOCS},
    inputs=PORTS_IN,
    outputs=PORT_OUT,
    example="InfiniteHorizonKalmanFilter(dt=0.1, A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.0], [0.1]], C=[[1.0, 0.0]], "
            "D=[[0.0]], G=[[0.0], [1.0]], Q=[[0.01]], R=[[0.1]])",
    example_args={"dt": 0.1, "A": [[0.9]], "B": [[0.1]]},
)
class InfiniteHorizonKalmanFilter(KalmanFilterBase, _LinearModel):
    def __init__(self, dt, A, B, C=None, D=None, G=None, Q=None, R=None, x_hat_0=None, *, x_eq=None, u_eq=None,
                 y_eq=None, c=None, **kwargs):
        n = np.atleast_2d(np.asarray(A, dtype=float)).shape[0]
        super().__init__(dt, x_hat_0, np.zeros((n, n)), n=n, **kwargs)
        A, B, C, D, G, Q, R = self._declare_model(_label(self), A, B, C, D, G, Q, R, x_eq, u_eq, y_eq, c)
        try:
            K, P = steady_state_kalman_gain(A, C, G, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError(f"{_label(self)}: the DARE has no stabilising solution ({exc}); check that "
                                 "(A, C) is detectable and (A, G Q^1/2) stabilisable") from None
        self.K, self.P = K, P
        self.declare_dynamic_parameter("K", K)

    def _predict(self, t, x, P, u, params):
        return self._propagate(x, u, params), P

    def _correct(self, t, x, P, u, y, params):
        return x + params["K"] @ self._innovation(x, u, y, params), P

    @classmethod
    def for_continuous_plant(cls, plant, x_eq, u_eq, dt, Q=None, R=None, G=None, x_hat_bar_0=None,
                             discretization_method="zoh", discretized_noise=False, **kwargs):
        """The steady-state filter of `KalmanFilter.for_continuous_plant` (deviation coordinates)."""
        Ad, Bd, C, D, Gd, Qd, _, _ = _continuous_model(cls.__name__, plant, x_eq, u_eq, dt, G, Q,
                                                       discretization_method, discretized_noise)
        return cls(dt, Ad, Bd, C, D, Gd, Qd, R, x_hat_bar_0, **kwargs)

    @classmethod
    def global_filter_for_continuous_plant(cls, plant, x_eq, u_eq, dt, Q=None, R=None, G=None, x_hat_0=None,
                                           discretization_method="zoh", discretized_noise=False, **kwargs):
        """The steady-state filter of `KalmanFilter.global_filter_for_continuous_plant` (absolute coordinates)."""
        model = _continuous_model(cls.__name__, plant, x_eq, u_eq, dt, G, Q, discretization_method,
                                  discretized_noise)
        offsets, x_hat_0 = _operating_point(model, x_eq, u_eq, x_hat_0)
        Ad, Bd, C, D, Gd, Qd, _, _ = model
        return cls(dt, Ad, Bd, C, D, Gd, Qd, R, x_hat_0, **offsets, **kwargs)


@block_info(
    category="estimation",
    summary="Continuous-time steady-state Kalman-Bucy filter.",
    description=(
        "x_hat' = A x_hat + B u + L (y - C x_hat - D u) with L = P C' R^-1 and P the stabilising solution of the "
        "continuous algebraic Riccati equation A P + P A' - P C' R^-1 C P + G Q G' = 0. Q and R are the "
        "intensities of the continuous process and measurement noise. The state is continuous; the output "
        "x_hat does not depend on the inputs directly."
    ),
    parameters={k: v for k, v in _LINEAR_DOCS.items() if k != "dt"} | {
        "A": ParamDoc("Continuous state matrix, (n, n).", type="array"),
        "Q": ParamDoc("Process-noise intensity, (q, q); identity when None.", type="array"),
        "R": ParamDoc("Measurement-noise intensity, (p, p); identity when None.", type="array")},
    inputs=[PortDoc("u", "Input u, (m,)."), PortDoc("y", "Measurement y, (p,).")],
    outputs=[PortDoc("x_hat", "Estimate x_hat(t).", shape="(n,)")],
    example="ContinuousTimeInfiniteHorizonKalmanFilter(A=[[0.0, 1.0], [0.0, 0.0]], B=[[0.0], [1.0]], "
            "C=[[1.0, 0.0]], D=[[0.0]], G=[[0.0], [1.0]], Q=[[1.0]], R=[[0.1]])",
    example_args={"A": [[-1.0]], "B": [[1.0]]},
)
class ContinuousTimeInfiniteHorizonKalmanFilter(LeafSystem, _LinearModel):
    def __init__(self, A, B, C=None, D=None, G=None, Q=None, R=None, x_hat_0=None, **kwargs):
        super().__init__(**kwargs)
        A, B, C, D, G, Q, R = self._declare_model(_label(self), A, B, C, D, G, Q, R)
        try:
            P = scipy.linalg.solve_continuous_are(A.T, C.T, G @ Q @ G.T, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError(f"{_label(self)}: the CARE has no stabilising solution ({exc}); check that "
                                 "(A, C) is detectable and (A, G Q^1/2) stabilisable") from None
        self.P = symmetric(P)
        self.L = np.linalg.solve(R, C @ self.P).T
        self.declare_dynamic_parameter("L", self.L)
        self.declare_input_port(name="u")
        self.declare_input_port(name="y")
        x0 = as_vector(_label(self), "x_hat_0", x_hat_0, self.n)
        self.declare_continuous_state(default_value=x0, ode=self._ode)
        self.declare_continuous_state_output(name="x_hat")

    @classmethod
    def for_continuous_plant(cls, plant, x_eq, u_eq, Q=None, R=None, G=None, x_hat_bar_0=None, **kwargs):
        """A Kalman-Bucy filter for `plant` linearised at (x_eq, u_eq), in deviation coordinates.

        Its inputs are u - u_eq and y - y_eq and it estimates x - x_eq
        (`x_hat_bar_0` is the prior mean of that deviation). `Q` and `R` are the
        continuous noise intensities; G=None means G = B. The plant must have
        one input port (u, as a vector); its output port 0 is the measurement.
        (x_eq, u_eq) should be an equilibrium: the deviation model has no drift term.
        """
        A, B, C, D, _, _ = linearize_plant(plant, x_eq, u_eq)
        return cls(A, B, C, D, G, Q, R, x_hat_bar_0, **kwargs)

    def _ode(self, time, state, u, y, **params):
        x = state.continuous_state
        u = jnp.reshape(jnp.asarray(u, jnp.float64), (-1,))
        y = jnp.reshape(jnp.asarray(y, jnp.float64), (-1,))
        return self._propagate(x, u, params) + params["L"] @ self._innovation(x, u, y, params)


@block_info(
    category="estimation",
    summary="Recursive least squares: estimates theta in y = phi' theta + e, with forgetting.",
    description=(
        "Every dt, with regressor phi (n_params,) (or (p, n_params) for a vector y) and measurement y: "
        "e = y - phi' theta, K = P phi (lambda I + phi' P phi)^-1, theta += K e, P = (P - K phi' P) / lambda. "
        "A forgetting factor lambda < 1 tracks slowly varying parameters. Outputs theta_hat, P and the a priori "
        "prediction error e, all held between samples."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "n_params": ParamDoc("Number of parameters.", type="int"),
        "theta_0": ParamDoc("Initial estimate, zeros when None.", type="array"),
        "P_0": ParamDoc("Initial covariance, 1e3 I when None.", type="array"),
        "forgetting_factor": ParamDoc("lambda in (0, 1]; 1 weights all samples equally."),
    },
    inputs=[PortDoc("phi", "Regressor, (n_params,) or (p, n_params)."), PortDoc("y", "Measurement, scalar or (p,).")],
    outputs=[PortDoc("theta_hat", "Parameter estimate.", shape="(n_params,)"),
             PortDoc("P", "Estimate covariance (up to the noise variance).", shape="(n_params, n_params)"),
             PortDoc("prediction_error", "A priori error y - phi' theta.", shape="(p,)")],
    example="RecursiveLeastSquares(dt=0.1, n_params=2, forgetting_factor=0.99)",
    example_args={"dt": 0.1, "n_params": 2},
)
class RecursiveLeastSquares(LeafSystem):
    def __init__(self, dt, n_params, theta_0=None, P_0=None, forgetting_factor=1.0, **kwargs):
        super().__init__(**kwargs)
        n = int(n_params)
        if not 0.0 < float(forgetting_factor) <= 1.0:
            raise ParameterError(f"{_label(self)}: forgetting_factor={forgetting_factor} must be in (0, 1]")
        if not float(dt) > 0:
            raise ParameterError(f"{_label(self)}: dt={dt!r} must be a positive sample period")
        theta0 = as_vector(_label(self), "theta_0", theta_0, n)
        P0 = as_matrix(_label(self), "P_0", P_0, n, n, default=1e3 * np.eye(n))
        self.declare_static_parameters(dt=float(dt), n_params=n)
        self.declare_dynamic_parameter("forgetting_factor", float(forgetting_factor))
        self.declare_input_port(name="phi")
        self.declare_input_port(name="y")
        self.declare_discrete_state(default_value={"theta": jnp.asarray(theta0), "P": jnp.asarray(P0)})
        for key, name in (("theta", "theta_hat"), ("P", "P")):
            self.declare_output_port(lambda time, state, *inputs, _k=key, **params: state.discrete_state[_k],
                                     name=name, requires_inputs=False)
        # Sample-and-hold of the a priori error (shaped like y, no size argument needed). Updates of one
        # block due together run in declaration order, so declaring it before the estimate's update
        # makes it see the pre-update estimate.
        self.declare_output_port(self._error, period=float(dt), offset=0.0, name="prediction_error")
        self.declare_periodic_update(self._tick, period=float(dt), offset=0.0)

    def _error(self, time, state, phi, y, **params):
        theta = state.discrete_state["theta"]
        Phi = jnp.reshape(jnp.asarray(phi, jnp.float64), (-1, theta.size))
        return jnp.reshape(jnp.asarray(y, jnp.float64), (-1,)) - Phi @ theta

    def _tick(self, time, state, phi, y, **params):
        ds = state.discrete_state
        theta, P, lam = ds["theta"], ds["P"], params["forgetting_factor"]
        Phi = jnp.reshape(jnp.asarray(phi, jnp.float64), (-1, theta.size))  # (p, n)
        y = jnp.reshape(jnp.asarray(y, jnp.float64), (-1,))
        e = y - Phi @ theta
        S = lam * jnp.eye(y.size) + Phi @ P @ Phi.T
        K = jnp.linalg.solve(S, Phi @ P).T
        P_new = symmetric((P - K @ Phi @ P) / lam)
        return {"theta": theta + K @ e, "P": P_new}


@block_info(
    category="estimation",
    summary="Discrete Luenberger observer with a fixed gain L.",
    description=(
        "Every dt: x_hat[n|n] = x_pred + L (y[n] - C x_pred - D u[n]), held until the next sample, then "
        "x_pred = A x_hat[n|n] + B u[n] (u[n], y[n] sampled at the tick). The estimation error obeys "
        "e[n] = (I - L C) A e[n-1], so choose L to make (I - L C) A stable; the steady-state Kalman gain of "
        "InfiniteHorizonKalmanFilter is one such L (the two blocks then coincide). A predictor gain L_p "
        "designed for A - L_p C corresponds to L = A^-1 L_p."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "A": ParamDoc("Discrete state matrix, (n, n).", type="array"),
        "B": ParamDoc("Input matrix, (n, m).", type="array"),
        "C": ParamDoc("Output matrix, (p, n).", type="array"),
        "L": ParamDoc("Observer gain, (n, p).", type="array"),
        "D": ParamDoc("Feedthrough matrix, (p, m); zeros when None.", type="array"),
        "x_hat_0": ParamDoc("Initial estimate of x(t0); zeros when None.", type="array"),
    },
    inputs=PORTS_IN,
    outputs=PORT_OUT,
    example="Luenberger(dt=0.1, A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.0], [0.1]], C=[[1.0, 0.0]], L=[[0.5], [1.0]])",
    example_args={"dt": 0.1, "A": [[0.9]], "B": [[0.1]], "C": [[1.0]], "L": [[0.5]]},
)
class Luenberger(KalmanFilterBase, _LinearModel):
    def __init__(self, dt, A, B, C, L, D=None, x_hat_0=None, **kwargs):
        n = np.atleast_2d(np.asarray(A, dtype=float)).shape[0]
        super().__init__(dt, x_hat_0, np.zeros((n, n)), n=n, **kwargs)
        A, B, C, D, *_ = self._declare_model(_label(self), A, B, C, D, None, None, None)
        self.declare_dynamic_parameter("L", as_matrix(_label(self), "L", L, n, C.shape[0]))

    def _predict(self, t, x, P, u, params):
        return self._propagate(x, u, params), P

    def _correct(self, t, x, P, u, y, params):
        return x + params["L"] @ self._innovation(x, u, y, params), P


# The nonlinear filters build on KalmanFilterBase above; imported last so that module can import this one.
from .nonlinear_estimators import AugmentedStateEKF, ExtendedKalmanFilter, UnscentedKalmanFilter  # noqa: E402
