"""Nonlinear state estimators: extended, unscented and augmented-state Kalman filters.

Same ports, timing and noise conventions as the linear filters of
`jaxonomy.library.state_estimators` (which re-exports these blocks): inputs
(0) u, (1) y; output x_hat[n|n]; every dt correct x_hat[n|n-1] with y[n], then
predict x_hat[n+1|n] with u[n] (both sampled at the tick). The models are JAX-traceable
functions `forward(x, u) -> x[n+1]` and `observation(x, u) -> y`; noise
matrices may be constants or functions of t (or of t, x, u).
"""

from __future__ import annotations

import inspect
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from ..framework.errors import ParameterError
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..optimization.plant import plant_functions, rk4_step
from ..framework.errors import block_label as _label
from .kalman import PORT_OUT, PORTS_IN, KalmanFilterBase, as_matrix, joseph_update, kalman_gain, symmetric

__all__ = ["ExtendedKalmanFilter", "UnscentedKalmanFilter", "AugmentedStateEKF"]

_NONLINEAR_METHODS = ("euler", "rk4", "zoh")


def _zoh_step(f, x, u, dt):
    """The exact zero-order-hold step of the local linearisation (exponential Euler):
    x + phi_1(A dt) dt f(x, u), with A = df/dx at (x, u) and phi_1(Z) = Z^-1 (e^Z - I), from the
    top-right column of expm([[A, f], [0, 0]] dt); exact for affine f, no inverse of A needed."""
    A = jax.jacfwd(lambda z: f(z, u))(x)
    n = x.shape[0]
    aug = jnp.zeros((n + 1, n + 1)).at[:n, :n].set(A).at[:n, n].set(f(x, u))
    return x + jax.scipy.linalg.expm(aug * dt)[:n, n]


def _van_loan(A, W, dt):
    """Q_d = int_0^dt e^{A s} W e^{A' s} ds from expm([[-A, W], [0, A']] dt) = [[., M12], [0, M22]]: M22' M12."""
    n = A.shape[0]
    M = jax.scipy.linalg.expm(jnp.block([[-A, W], [jnp.zeros((n, n)), A.T]]) * dt)
    return M[n:, n:].T @ M[:n, n:]


def _arity(fn: Callable) -> int:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return 1
    return sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty for p in params)


def _time_function(fn, value_name: str):
    """A noise matrix given as a constant, `fn(t)` or `fn(t, x, u)`, as `g(t, x, u)`."""
    if fn is None:
        raise ParameterError(f"{value_name} is required")
    if not callable(fn):
        M = jnp.asarray(fn, jnp.float64)
        return lambda t, x, u: M
    if _arity(fn) >= 3:
        return lambda t, x, u: jnp.asarray(fn(t, x, u), jnp.float64)
    return lambda t, x, u: jnp.asarray(fn(t), jnp.float64)


_NONLINEAR_DOCS = {
    "dt": ParamDoc("Sample period.", unit="s"),
    "forward": ParamDoc("forward(x, u) -> x[n+1], the discrete dynamics (JAX-traceable).", type="callable"),
    "observation": ParamDoc("observation(x, u) -> y, the measurement model (JAX-traceable).", type="callable"),
    "G_func": ParamDoc("G_func(t) (or (t, x, u)) -> G, the process-noise input matrix; a constant matrix "
                       "is accepted.", type="callable"),
    "Q_func": ParamDoc("Q_func(t) (or (t, x, u)) -> Q = Cov(w).", type="callable"),
    "R_func": ParamDoc("R_func(t) (or (t, x, u)) -> R = Cov(v).", type="callable"),
    "x_hat_0": ParamDoc("Prior mean of x(t0), (n,).", type="array"),
    "P_hat_0": ParamDoc("Prior covariance of x(t0), (n, n).", type="array"),
    "is_feedthrough": ParamDoc("True: output x_hat[n|n] (uses y[n]). False: output the prediction "
                               "x_hat[n|n-1]."),
}


class _NonlinearModel:
    def _declare_nonlinear(self, forward, observation, G_func, Q_func, R_func):
        for name, fn in (("forward", forward), ("observation", observation)):
            if not callable(fn):
                raise ParameterError(f"{_label(self)}: {name} must be a function (x, u) -> array, got {fn!r}")
        self._forward, self._observation = forward, observation
        self._G = _time_function(G_func, f"{_label(self)}: G_func")
        self._Q = _time_function(Q_func, f"{_label(self)}: Q_func")
        self._R = _time_function(R_func, f"{_label(self)}: R_func")

    def _f(self, x, u):
        return jnp.reshape(jnp.asarray(self._forward(x, u), jnp.float64), (-1,))

    def _h(self, x, u):
        return jnp.reshape(jnp.asarray(self._observation(x, u), jnp.float64), (-1,))

    def _process_noise(self, t, x, u):
        G = self._G(t, x, u)
        G = jnp.reshape(G, (x.size, -1)) if G.ndim < 2 else G
        return G @ jnp.atleast_2d(self._Q(t, x, u)) @ G.T

    @staticmethod
    def _continuous_forward(plant, dt, G_func, Q_func, method, discretized_noise, label):
        """(forward, observation, G_func, Q_func) of a continuous plant discretised over dt."""
        if method not in _NONLINEAR_METHODS:
            raise ParameterError(f"{label}: discretization_method={method!r} is not one of {_NONLINEAR_METHODS}")
        fns = plant_functions(plant)
        if method == "euler":
            def forward(x, u):
                return x + dt * fns.f(x, u)
        elif method == "zoh":
            def forward(x, u):
                return _zoh_step(fns.f, x, u, dt)
        else:
            def forward(x, u):
                return rk4_step(fns.f, x, u, dt)
        observation = fns.h
        if discretized_noise:
            G, Q = _time_function(G_func, f"{label}: G_func"), _time_function(Q_func, f"{label}: Q_func")

            def Qd(t, x, u):
                Gt = jnp.atleast_2d(G(t, x, u))
                W = Gt @ jnp.atleast_2d(Q(t, x, u)) @ Gt.T
                if method == "zoh":  # Van Loan with the local Jacobian
                    return _van_loan(jax.jacfwd(lambda z: fns.f(z, u))(x), W, dt)
                return W * dt

            return forward, observation, (lambda t, x, u: jnp.eye(x.size)), Qd
        return forward, observation, G_func, Q_func


@block_info(
    category="estimation",
    summary="Extended Kalman filter for x[n+1] = forward(x, u) + G w, y = observation(x, u) + v.",
    description=(
        "Linearises forward and observation with jax.jacfwd at the current estimate every sample, then runs the "
        "Kalman predict and correct steps (Joseph form). Timing as the other discrete filters: correct with y[n], "
        "output x_hat[n|n], predict x_hat[n+1|n] with u[n] (both sampled at the tick). "
        "ExtendedKalmanFilter.for_continuous_plant builds forward and observation from a continuous plant block "
        "(Euler, RK4 or the exact ZOH step of the linearisation over dt); from_operators takes constant noise "
        "matrices and optional Jacobians."
    ),
    parameters=_NONLINEAR_DOCS,
    inputs=PORTS_IN,
    outputs=PORT_OUT,
    mcp=False,
    example="ExtendedKalmanFilter(0.01, lambda x, u: x + 0.01 * jnp.array([x[1], -jnp.sin(x[0])]), "
            "lambda x, u: x[:1], lambda t: jnp.eye(2), lambda t: 1e-4 * jnp.eye(2), lambda t: jnp.eye(1), "
            "jnp.zeros(2), jnp.eye(2))",
    example_args={"dt": 0.1, "forward": lambda x, u: x, "observation": lambda x, u: x, "G_func": np.eye(1),
                  "Q_func": np.eye(1), "R_func": np.eye(1), "x_hat_0": np.zeros(1), "P_hat_0": np.eye(1)},
)
class ExtendedKalmanFilter(KalmanFilterBase, _NonlinearModel):
    def __init__(self, dt, forward, observation, G_func, Q_func, R_func, x_hat_0, P_hat_0, is_feedthrough=True,
                 **kwargs):
        super().__init__(dt, x_hat_0, P_hat_0, is_feedthrough=is_feedthrough, **kwargs)
        self._declare_nonlinear(forward, observation, G_func, Q_func, R_func)

    def _predict(self, t, x, P, u, params):
        F = jax.jacfwd(self._f)(x, u)
        return self._f(x, u), symmetric(F @ P @ F.T + self._process_noise(t, x, u))

    def _correct(self, t, x, P, u, y, params):
        H = jax.jacfwd(self._h)(x, u)
        R = jnp.atleast_2d(self._R(t, x, u))
        K = kalman_gain(P, H, R)
        return x + K @ (y - self._h(x, u)), joseph_update(P, K, H, R)

    @classmethod
    def for_continuous_plant(cls, plant, dt, G_func, Q_func, R_func, x_hat_0, P_hat_0,
                             discretization_method="euler", discretized_noise=False, **kwargs):
        """A filter whose model is `plant` (continuous, one input port u, output port 0 measured).

        `discretization_method` is 'euler' (x + dt f), 'rk4' (one RK4 step
        over dt with u held) or 'zoh' (the exact zero-order-hold step of the
        linearisation at (x, u), x + phi_1(A dt) dt f: exact for a linear plant).
        With `discretized_noise=True`, `Q_func` is the continuous noise
        intensity and the filter uses G Q G' dt (Van Loan's integral with the
        local Jacobian for 'zoh').
        """
        forward, observation, G, Q = cls._continuous_forward(plant, dt, G_func, Q_func, discretization_method,
                                                            discretized_noise, cls.__name__)
        return cls(dt, forward, observation, G, Q, R_func, x_hat_0, P_hat_0, **kwargs)

    @classmethod
    def from_operators(cls, dt, forward, observation, Q, R, x_hat_0, P_hat_0, G=None, **kwargs):
        """A filter from `forward(x, u)`, `observation(x, u)` and constant Q, R (and G, identity by default)."""
        n = int(np.asarray(x_hat_0).size)
        G = np.eye(n) if G is None else G
        return cls(dt, forward, observation, G, Q, R, x_hat_0, P_hat_0, **kwargs)


@block_info(
    category="estimation",
    summary="Unscented Kalman filter (scaled sigma points) for nonlinear discrete models.",
    description=(
        "Propagates 2n+1 sigma points through forward and observation instead of linearising. The scaling "
        "lambda = alpha^2 (n + kappa) - n sets their spread; beta = 2 is optimal for Gaussian priors. Same "
        "signature, timing and classmethods as ExtendedKalmanFilter, plus alpha, beta and kappa."
    ),
    parameters={**_NONLINEAR_DOCS, "alpha": "Sigma-point spread (0 < alpha <= 1).",
                "beta": "Prior-distribution parameter (2 for Gaussian).", "kappa": "Secondary scaling."},
    inputs=PORTS_IN,
    outputs=PORT_OUT,
    mcp=False,
    example="UnscentedKalmanFilter(0.01, forward, observation, lambda t: jnp.eye(2), lambda t: 1e-4 * jnp.eye(2), "
            "lambda t: jnp.eye(1), jnp.zeros(2), jnp.eye(2), alpha=1.0, beta=2.0)",
    example_args={"dt": 0.1, "forward": lambda x, u: x, "observation": lambda x, u: x, "G_func": np.eye(1),
                  "Q_func": np.eye(1), "R_func": np.eye(1), "x_hat_0": np.zeros(1), "P_hat_0": np.eye(1)},
)
class UnscentedKalmanFilter(KalmanFilterBase, _NonlinearModel):
    def __init__(self, dt, forward, observation, G_func, Q_func, R_func, x_hat_0, P_hat_0, is_feedthrough=True,
                 alpha=1.0, beta=0.0, kappa=0.0, **kwargs):
        super().__init__(dt, x_hat_0, P_hat_0, is_feedthrough=is_feedthrough, **kwargs)
        self._declare_nonlinear(forward, observation, G_func, Q_func, R_func)
        n = self.nx
        lam = alpha**2 * (n + kappa) - n
        if not n + lam > 0:
            raise ParameterError(f"{_label(self)}: alpha={alpha}, kappa={kappa} give n + lambda = {n + lam} <= 0; "
                                 "raise alpha or kappa")
        self.declare_static_parameters(alpha=float(alpha), beta=float(beta), kappa=float(kappa))
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + 1.0 - alpha**2 + beta
        self._scale, self._wm, self._wc = n + lam, jnp.asarray(wm), jnp.asarray(wc)

    def _sigma_points(self, x, P):
        S = jnp.linalg.cholesky(symmetric(P) * self._scale + 1e-12 * jnp.eye(x.size))
        return jnp.concatenate([x[None], x[None] + S.T, x[None] - S.T])

    def _moments(self, Y):
        mean = self._wm @ Y
        dY = Y - mean
        return mean, dY, (dY.T * self._wc) @ dY

    def _predict(self, t, x, P, u, params):
        X = jax.vmap(lambda s: self._f(s, u))(self._sigma_points(x, P))
        mean, _, cov = self._moments(X)
        return mean, symmetric(cov + self._process_noise(t, x, u))

    def _correct(self, t, x, P, u, y, params):
        X = self._sigma_points(x, P)
        Y = jax.vmap(lambda s: self._h(s, u))(X)
        y_hat, dY, Pyy = self._moments(Y)
        Pyy = symmetric(Pyy + jnp.atleast_2d(self._R(t, x, u)))
        Pxy = ((X - x).T * self._wc) @ dY
        K = jnp.linalg.solve(Pyy, Pxy.T).T
        return x + K @ (y - y_hat), symmetric(P - K @ Pyy @ K.T)

    for_continuous_plant = ExtendedKalmanFilter.__dict__["for_continuous_plant"]
    from_operators = ExtendedKalmanFilter.__dict__["from_operators"]


@block_info(
    category="estimation",
    summary="EKF on the state augmented with unknown constant parameters (joint state and parameter estimation).",
    description=(
        "Estimates x and theta of x[n+1] = forward(x, u, theta) + G_x w, y = observation(x, u, theta) + v, "
        "with theta modelled as a random walk of covariance Q_theta per sample. Runs an extended Kalman filter "
        "on z = [x, theta]; outputs x_hat and theta_hat."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "nx": ParamDoc("Number of states.", type="int"),
        "n_params": ParamDoc("Number of parameters theta.", type="int"),
        "forward": ParamDoc("forward(x, u, theta) -> x[n+1].", type="callable"),
        "observation": ParamDoc("observation(x, u, theta) -> y.", type="callable"),
        "G_x_func": ParamDoc("G_x_func(t) -> G_x, the state-noise input matrix (or a constant).", type="callable"),
        "Q_x_func": ParamDoc("Q_x_func(t) -> Cov of the state noise (or a constant).", type="callable"),
        "Q_theta": ParamDoc("Random-walk covariance of theta per sample, (n_params, n_params).", type="array"),
        "R_func": ParamDoc("R_func(t) -> measurement covariance (or a constant).", type="callable"),
        "x_hat_0": ParamDoc("Prior mean of x(t0).", type="array"),
        "P_hat_0_x": ParamDoc("Prior covariance of x(t0).", type="array"),
        "theta_hat_0": ParamDoc("Prior mean of theta.", type="array"),
        "P_hat_0_theta": ParamDoc("Prior covariance of theta.", type="array"),
    },
    inputs=PORTS_IN,
    outputs=[PortDoc("x_hat", "State estimate.", shape="(nx,)"),
             PortDoc("theta_hat", "Parameter estimate.", shape="(n_params,)")],
    mcp=False,
    example="AugmentedStateEKF(0.1, 1, 1, lambda x, u, th: th[0] * x + u, lambda x, u, th: x, ...)",
    example_args={"dt": 0.1, "nx": 1, "n_params": 1, "forward": lambda x, u, th: th * x,
                  "observation": lambda x, u, th: x, "G_x_func": np.eye(1), "Q_x_func": np.eye(1),
                  "Q_theta": np.eye(1), "R_func": np.eye(1), "x_hat_0": np.zeros(1), "P_hat_0_x": np.eye(1),
                  "theta_hat_0": np.ones(1), "P_hat_0_theta": np.eye(1)},
)
class AugmentedStateEKF(ExtendedKalmanFilter):
    def __init__(self, dt, nx, n_params, forward, observation, G_x_func, Q_x_func, Q_theta, R_func, x_hat_0,
                 P_hat_0_x, theta_hat_0, P_hat_0_theta, **kwargs):
        nx, nt = int(nx), int(n_params)
        Gx = _time_function(G_x_func, "AugmentedStateEKF: G_x_func")
        Qx = _time_function(Q_x_func, "AugmentedStateEKF: Q_x_func")
        Qt = jnp.asarray(as_matrix("AugmentedStateEKF", "Q_theta", Q_theta, nt, nt))

        def f(z, u):
            x_next = jnp.reshape(jnp.asarray(forward(z[:nx], u, z[nx:])), (nx,))
            return jnp.concatenate([x_next, z[nx:]])

        def h(z, u):
            return observation(z[:nx], u, z[nx:])

        def G(t, z, u):
            g = jnp.atleast_2d(Gx(t, z[:nx], u)).reshape(nx, -1)
            return jax.scipy.linalg.block_diag(g, jnp.eye(nt))

        def Q(t, z, u):
            return jax.scipy.linalg.block_diag(jnp.atleast_2d(Qx(t, z[:nx], u)), Qt)

        z0 = np.concatenate([np.reshape(x_hat_0, nx), np.reshape(theta_hat_0, nt)])
        P0 = scipy.linalg.block_diag(np.reshape(P_hat_0_x, (nx, nx)), np.reshape(P_hat_0_theta, (nt, nt)))
        super().__init__(dt, f, h, G, Q, R_func, z0, P0, **kwargs)
        self.declare_static_parameters(nx=nx, n_params=nt)
        self.configure_output_port(0, lambda time, state, *inputs, **params: state.discrete_state["x_hat"][:nx],
                                   requires_inputs=False)
        self.declare_output_port(lambda time, state, *inputs, **params: state.discrete_state["x_hat"][nx:],
                                 name="theta_hat", requires_inputs=False)
