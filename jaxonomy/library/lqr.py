"""Linear-quadratic regulators: continuous, discrete, finite-horizon, and LQG.

The infinite-horizon gains come from SciPy's algebraic Riccati solvers
(`solve_continuous_are`, `solve_discrete_are`) and agree with python-control's
`lqr`/`dlqr`/`lqe`; the finite-horizon regulator integrates the Riccati
differential equation backwards in time with RK4 in JAX (a fixed grid compiles
in a fraction of the time an adaptive diffrax solve takes here, and is accurate
to about 1e-9 with the default 2000 steps on well-scaled problems).
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.errors import block_label as _label
from ..analysis.state_space import state_space_matrices

__all__ = [
    "LinearQuadraticRegulator",
    "DiscreteTimeLinearQuadraticRegulator",
    "FiniteHorizonLinearQuadraticRegulator",
    "LinearQuadraticGaussian",
    "lqr_gain",
    "dlqr_gain",
    "kalman_bucy_gain",
]


def _weights(block: str, A: np.ndarray, B: np.ndarray, Q, R) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if Q.shape == (1, 1) and n > 1:
        raise ParameterError(f"{block}: Q must be ({n}, {n}) for {n} states, got a scalar")
    if Q.shape != (n, n):
        raise ParameterError(f"{block}: Q has shape {Q.shape}; with A ({n}, {n}) it must be ({n}, {n})")
    if R.shape != (m, m):
        raise ParameterError(f"{block}: R has shape {R.shape}; with B ({n}, {m}) it must be ({m}, {m})")
    if not np.allclose(Q, Q.T, atol=1e-12 * max(1.0, np.abs(Q).max())):
        raise ParameterError(f"{block}: Q must be symmetric")
    if not np.allclose(R, R.T, atol=1e-12 * max(1.0, np.abs(R).max())):
        raise ParameterError(f"{block}: R must be symmetric")
    if np.min(np.linalg.eigvalsh(R)) <= 0:
        raise ParameterError(f"{block}: R must be positive definite (every control must cost something), "
                             f"its eigenvalues are {np.linalg.eigvalsh(R)}")
    if np.min(np.linalg.eigvalsh(Q)) < -1e-10 * max(1.0, np.abs(Q).max()):
        raise ParameterError(f"{block}: Q must be positive semi-definite, its eigenvalues are "
                             f"{np.linalg.eigvalsh(Q)}")
    return Q, R


def _plant(block: str, A, B) -> tuple[np.ndarray, np.ndarray]:
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    A, B, _, _ = state_space_matrices(block, A, B, np.zeros((1, n)), 0.0)
    return A, B


def lqr_gain(A, B, Q, R, block: str = "lqr") -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the continuous LQR: A'P + PA - PBR^-1B'P + Q = 0, K = R^-1 B'P."""
    A, B = _plant(block, A, B)
    Q, R = _weights(block, A, B, Q, R)
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(f"{block}: the continuous Riccati equation has no stabilising solution ({exc}); "
                             "check that (A, B) is stabilisable and (A, Q) has no unobservable modes on the "
                             "imaginary axis") from None
    return np.linalg.solve(R, B.T @ P), P


def dlqr_gain(A, B, Q, R, block: str = "dlqr") -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the discrete LQR: P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q, K = (R + B'PB)^-1 B'PA."""
    A, B = _plant(block, A, B)
    Q, R = _weights(block, A, B, Q, R)
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(f"{block}: the discrete Riccati equation has no stabilising solution ({exc}); "
                             "check that (A, B) is stabilisable and (A, Q) has no unobservable modes on the "
                             "unit circle") from None
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


def kalman_bucy_gain(A, C, G, Qn, Rn, block: str = "lqe") -> tuple[np.ndarray, np.ndarray]:
    """(L, P) of the steady-state Kalman-Bucy filter: AP + PA' - PC'Rn^-1CP + G Qn G' = 0, L = P C' Rn^-1."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    G = np.atleast_2d(np.asarray(G, dtype=float))
    n, p = A.shape[0], C.shape[0]
    if G.shape[0] != n:
        raise ParameterError(f"{block}: G has shape {G.shape}; it must have {n} rows (one per state)")
    Qn = np.atleast_2d(np.asarray(Qn, dtype=float))
    Rn = np.atleast_2d(np.asarray(Rn, dtype=float))
    if Qn.shape != (G.shape[1], G.shape[1]):
        raise ParameterError(f"{block}: Qn has shape {Qn.shape}; with G {G.shape} it must be "
                             f"({G.shape[1]}, {G.shape[1]})")
    if Rn.shape != (p, p):
        raise ParameterError(f"{block}: Rn has shape {Rn.shape}; with C {C.shape} it must be ({p}, {p})")
    if np.min(np.linalg.eigvalsh(0.5 * (Rn + Rn.T))) <= 0:
        raise ParameterError(f"{block}: the measurement noise covariance Rn must be positive definite")
    try:
        P = scipy.linalg.solve_continuous_are(A.T, C.T, G @ Qn @ G.T, Rn)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(f"{block}: the filter Riccati equation has no stabilising solution ({exc}); "
                             "check that (C, A) is detectable") from None
    return np.linalg.solve(Rn, C @ P).T, P


@block_info(
    category="control",
    summary="Continuous-time LQR state feedback u = -K x.",
    description=(
        "Computes the optimal gain K = R^-1 B'P of the infinite-horizon cost integral(x'Qx + u'Ru) dt from the "
        "continuous algebraic Riccati equation A'P + PA - PBR^-1B'P + Q = 0 at construction (SciPy; equal to "
        "python-control's lqr). The block outputs u = -K x for its input x. K is kept as the attribute K and as "
        "the dynamic parameter 'K', so a new gain can be set in a context without recompiling."
    ),
    parameters={
        "A": ParamDoc("Plant state matrix, (n, n).", type="array"),
        "B": ParamDoc("Plant input matrix, (n, m).", type="array"),
        "Q": ParamDoc("State weight, (n, n), symmetric positive semi-definite.", type="array"),
        "R": ParamDoc("Input weight, (m, m), symmetric positive definite.", type="array"),
    },
    inputs=[PortDoc("in_0", "Plant state x.", shape="(n,)")],
    outputs=[PortDoc("out_0", "Control u = -K x.", shape="(m,)")],
    example="LinearQuadraticRegulator(A=[[0, 1], [0, 0]], B=[[0], [1]], Q=[[1, 0], [0, 1]], R=[[1]])",
    example_args={"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "Q": [[1.0, 0.0], [0.0, 1.0]],
                  "R": [[1.0]]},
)
class LinearQuadraticRegulator(LeafSystem):
    def __init__(self, A, B, Q, R, **kwargs):
        super().__init__(**kwargs)
        self.K, self.P = lqr_gain(A, B, Q, R, block=_label(self))
        self.declare_dynamic_parameter("K", self.K)
        self.declare_input_port()
        self.declare_output_port(self._control, requires_inputs=True)

    def _control(self, time, state, x, **params):
        K = params["K"]
        return -K @ jnp.reshape(x, (K.shape[1],))


@block_info(
    category="control",
    summary="Discrete-time LQR u[k] = -K x[k], sampled and held every dt.",
    description=(
        "For the discrete plant x[k+1] = A x[k] + B u[k] (A, B already discrete), computes "
        "K = (R + B'PB)^-1 B'PA from the discrete algebraic Riccati equation (SciPy; equal to python-control's "
        "dlqr). Every dt seconds, from the start time, the block samples its input x and holds u = -K x until the "
        "next sample. K is the attribute K and the dynamic parameter 'K'."
    ),
    parameters={
        "A": ParamDoc("Discrete plant state matrix, (n, n).", type="array"),
        "B": ParamDoc("Discrete plant input matrix, (n, m).", type="array"),
        "Q": ParamDoc("State weight, (n, n), symmetric positive semi-definite.", type="array"),
        "R": ParamDoc("Input weight, (m, m), symmetric positive definite.", type="array"),
        "dt": ParamDoc("Sample period.", unit="s"),
    },
    inputs=[PortDoc("in_0", "Plant state x, sampled every dt.", shape="(n,)")],
    outputs=[PortDoc("out_0", "Control u[k] = -K x[k], held between samples.", shape="(m,)")],
    example="DiscreteTimeLinearQuadraticRegulator(A=[[1, 0.1], [0, 1]], B=[[0.005], [0.1]], Q=[[1, 0], [0, 1]], "
            "R=[[1]], dt=0.1)",
    example_args={"A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.005], [0.1]], "Q": [[1.0, 0.0], [0.0, 1.0]],
                  "R": [[1.0]], "dt": 0.1},
)
class DiscreteTimeLinearQuadraticRegulator(LeafSystem):
    def __init__(self, A, B, Q, R, dt, **kwargs):
        super().__init__(**kwargs)
        dt = float(dt)
        if not dt > 0:
            raise ParameterError(f"{_label(self)}: dt={dt!r} must be a positive sample period in seconds")
        self.dt = dt
        self.K, self.P = dlqr_gain(A, B, Q, R, block=_label(self))
        self.declare_static_parameter("dt", dt)
        self.declare_dynamic_parameter("K", self.K)
        self.declare_input_port()
        self.declare_output_port(self._control, period=dt, offset=0.0, default_value=jnp.zeros(self.K.shape[0]))

    def _control(self, time, state, x, **params):
        K = params["K"]
        return -K @ jnp.reshape(x, (K.shape[1],))


@block_info(
    category="control",
    summary="Continuous LQG controller: LQR gain on a Kalman-Bucy state estimate; input y, output u.",
    description=(
        "Combines the LQR gain K (from A, B, Qc, Rc) with the steady-state Kalman-Bucy gain L (from A, C, G, "
        "Qn, Rn; equal to python-control's lqe). The block's state is the estimate x_hat: "
        "x_hat' = A x_hat + B u + L (y - C x_hat - D u), with u = -K x_hat. By the separation principle the "
        "closed loop has the eigenvalues of A - BK and of A - LC. K and L are attributes and dynamic parameters."
    ),
    parameters={
        "A": ParamDoc("Plant state matrix, (n, n).", type="array"),
        "B": ParamDoc("Plant input matrix, (n, m).", type="array"),
        "C": ParamDoc("Plant output matrix, (p, n).", type="array"),
        "D": ParamDoc("Plant feedthrough matrix, (p, m).", type="array"),
        "Qn": ParamDoc("Process noise intensity, (g, g) for the noise entering through G.", type="array"),
        "Rn": ParamDoc("Measurement noise intensity, (p, p), positive definite.", type="array"),
        "Qc": ParamDoc("LQR state weight, (n, n).", type="array"),
        "Rc": ParamDoc("LQR input weight, (m, m), positive definite.", type="array"),
        "G": ParamDoc("Process noise input matrix, (n, g); identity when omitted.", type="array"),
        "x_hat_0": ParamDoc("Initial state estimate, length n; zeros when omitted.", type="array"),
    },
    inputs=[PortDoc("in_0", "Measured plant output y.", shape="(p,)")],
    outputs=[PortDoc("out_0", "Control u = -K x_hat.", shape="(m,)")],
    example="LinearQuadraticGaussian(A=[[0, 1], [0, 0]], B=[[0], [1]], C=[[1, 0]], D=[[0]], Qn=[[1, 0], [0, 1]], "
            "Rn=[[0.1]], Qc=[[1, 0], [0, 1]], Rc=[[1]])",
    example_args={"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]], "D": [[0.0]],
                  "Qn": [[1.0, 0.0], [0.0, 1.0]], "Rn": [[0.1]], "Qc": [[1.0, 0.0], [0.0, 1.0]], "Rc": [[1.0]]},
)
class LinearQuadraticGaussian(LeafSystem):
    def __init__(self, A, B, C, D, Qn, Rn, Qc, Rc, G=None, x_hat_0=None, **kwargs):
        super().__init__(**kwargs)
        A, B, C, D = state_space_matrices(_label(self), A, B, C, D)
        n = A.shape[0]
        G = np.eye(n) if G is None else np.asarray(G, dtype=float).reshape(n, -1)
        self.K, self.P = lqr_gain(A, B, Qc, Rc, block=_label(self))
        self.L, self.Pe = kalman_bucy_gain(A, C, G, Qn, Rn, block=_label(self))
        x_hat_0 = np.zeros(n) if x_hat_0 is None else np.asarray(x_hat_0, dtype=float).reshape(n)
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D), ("K", self.K), ("L", self.L)):
            self.declare_dynamic_parameter(name, value)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x_hat_0), ode=self._ode)
        self.declare_output_port(self._control, requires_inputs=False)

    def _control(self, time, state, *inputs, **params):
        return -params["K"] @ state.continuous_state

    def _ode(self, time, state, y, **params):
        A, B, C, D, K, L = (params[k] for k in "ABCDKL")
        x_hat = state.continuous_state
        u = -K @ x_hat
        y = jnp.reshape(y, (C.shape[0],))
        return A @ x_hat + B @ u + L @ (y - C @ x_hat - D @ u)


def _as_time_function(value: Any, name: str, block: str) -> Callable:
    if value is None:
        return None
    if callable(value):
        return value
    arr = jnp.asarray(np.asarray(value, dtype=float))
    return lambda t: arr


@block_info(
    category="control",
    summary="Finite-horizon, time-varying LQR about a nominal trajectory (Riccati ODE solved backwards).",
    description=(
        "Linearises the plant along the nominal trajectory (x_0(t), u_0(t)) with exact Jacobians, and "
        "minimises (x(tf) - x_d(tf))' Qf (x(tf) - x_d(tf)) + integral of (x - x_d)'Q(x - x_d) + (u - u_d)'R(u - u_d) "
        "+ 2 (x - x_d)'N(u - u_d) over [t0, tf]. The Riccati equation -S' = Q + SA + A'S - (SB + N) R^-1 (B'S + N'), "
        "S(tf) = Qf, and its affine companion for tracking are integrated backwards at construction with "
        "classical RK4 in JAX (n_steps steps, cubic Hermite interpolation between them). The block outputs u = u_0 - K(t)(x - x_0) + k(t), "
        "K = R^-1 (B'S + N'). Outside [t0, tf] the gains at the nearest end are used."
    ),
    parameters={
        "t0": ParamDoc("Start of the horizon.", unit="s"),
        "tf": ParamDoc("End of the horizon.", unit="s"),
        "plant": ParamDoc("The plant: a block or diagram with input 0 = u and continuous state x.",
                          type="system"),
        "Qf": ParamDoc("Terminal state weight, (n, n).", type="array"),
        "func_Q": ParamDoc("State weight Q(t), (n, n): a function of t or a constant matrix.", type="callable"),
        "func_R": ParamDoc("Input weight R(t), (m, m), positive definite: a function of t or a constant.",
                           type="callable"),
        "func_N": ParamDoc("Cross weight N(t), (n, m): a function of t, a constant, or None for zero.",
                           type="callable"),
        "func_x_0": ParamDoc("Nominal state trajectory x_0(t) (JAX-traceable); None for the origin.",
                             type="callable"),
        "func_u_0": ParamDoc("Nominal input u_0(t); None for zero. Its shape tells the plant's input shape "
                             "(needed when input 0 is not scalar, except for LTI blocks).", type="callable"),
        "func_x_d": ParamDoc("Desired state x_d(t); None means x_0.", type="callable"),
        "func_u_d": ParamDoc("Desired input u_d(t); None means u_0.", type="callable"),
        "n_steps": ParamDoc("RK4 steps over [t0, tf] for the Riccati equation (error ~ (horizon/n_steps)^4); "
                            "raise it for fast dynamics.", type="int"),
    },
    inputs=[PortDoc("in_0", "Plant state x.", shape="(n,)")],
    outputs=[PortDoc("out_0", "Control u(t).", shape="(m,)")],
    example="FiniteHorizonLinearQuadraticRegulator(0.0, 5.0, plant, Qf, Q, R)",
    mcp=False,
)
class FiniteHorizonLinearQuadraticRegulator(LeafSystem):
    def __init__(self, t0, tf, plant, Qf, func_Q, func_R, func_N=None, func_x_0=None, func_u_0=None,
                 func_x_d=None, func_u_d=None, n_steps: int = 2000, **kwargs):
        super().__init__(**kwargs)
        from ..analysis.open_loop import open_loop

        t0, tf = float(t0), float(tf)
        if not tf > t0:
            raise ParameterError(f"{_label(self)}: tf={tf} must be after t0={t0}")
        self.t0, self.tf = t0, tf
        label = _label(self)
        u_nominal = _as_time_function(func_u_0, "func_u_0", label)
        ctx = plant.create_context()
        # The plant's input shape: from the nominal input if given (else the block's own hint, or a scalar).
        u_template = None if u_nominal is None else u_nominal(jnp.asarray(t0))
        model = open_loop(plant, ctx, [plant.input_ports[0]], [], u0=u_template)
        n, m = int(model.x0.size), int(model.u0.size)
        self.n, self.m = n, m
        self._model = model
        self._Q = _as_time_function(func_Q, "func_Q", label)
        self._R = _as_time_function(func_R, "func_R", label)
        self._N = _as_time_function(func_N, "func_N", label) or (lambda t: jnp.zeros((n, m)))
        self._x0 = _as_time_function(func_x_0, "func_x_0", label) or (lambda t: jnp.zeros(n))
        self._u0 = u_nominal or (lambda t: jnp.zeros(m))
        self._xd = _as_time_function(func_x_d, "func_x_d", label)
        self._ud = _as_time_function(func_u_d, "func_u_d", label)
        Qf = np.atleast_2d(np.asarray(Qf, dtype=float))
        if Qf.shape != (n, n):
            raise ParameterError(f"{label}: Qf has shape {Qf.shape}; the plant has {n} states, so it must be "
                                 f"({n}, {n})")
        if int(n_steps) < 1:
            raise ParameterError(f"{label}: n_steps={n_steps!r} must be a positive number of integration steps")
        self._solution = self._solve_riccati(jnp.asarray(Qf), int(n_steps))
        self._riccati_jit = jax.jit(self._riccati)
        self._gain_jit = jax.jit(self._gain)
        self.declare_input_port()
        self.declare_output_port(self._control, requires_inputs=True)

    # -- the linearised problem --------------------------------------------------------
    def _linear(self, t):
        """A(t), B(t) and the drift c(t) = f(x_0, u_0) - x_0' of the nominal trajectory."""
        x0, u0 = self._x0(t), self._u0(t)
        f = lambda x, u: self._model.f(x, u, t)
        A, B = jax.jacfwd(f, argnums=(0, 1))(x0, u0)
        _, x0_dot = jax.jvp(self._x0, (t,), (jnp.ones_like(t),))
        c = f(x0, u0) - x0_dot
        return A, B, c

    def _deviations(self, t):
        """x_d - x_0 and u_d - u_0 (zero when no desired trajectory is given)."""
        n, m = self.n, self.m
        dx = jnp.zeros(n) if self._xd is None else self._xd(t) - self._x0(t)
        du = jnp.zeros(m) if self._ud is None else self._ud(t) - self._u0(t)
        return dx, du

    def _rhs(self, t, y, args):
        S, s = y
        A, B, c = self._linear(t)
        Q, R, N = self._Q(t), self._R(t), self._N(t)
        dx, du = self._deviations(t)
        M = S @ B + N
        K = jnp.linalg.solve(R, M.T)
        dS = -(Q + S @ A + A.T @ S - M @ K)
        dS = 0.5 * (dS + dS.T)
        ds = -((A - B @ K).T @ s + M @ jnp.linalg.solve(R, N.T @ dx) - Q @ dx + S @ (B @ du + c))
        return dS, ds

    def _solve_riccati(self, Qf, n_steps: int):
        """Classical RK4 backwards from tf on a uniform grid; values and slopes are kept for Hermite interpolation."""
        dx_f, _ = self._deviations(jnp.asarray(self.tf))
        y_f = (Qf, -Qf @ dx_f)
        h = (self.t0 - self.tf) / n_steps  # negative: backwards in time

        def add(y, k, a):
            return jax.tree_util.tree_map(lambda u, v: u + a * v, y, k)

        def rk4(y, t):
            k1 = self._rhs(t, y, None)
            k2 = self._rhs(t + h / 2, add(y, k1, h / 2), None)
            k3 = self._rhs(t + h / 2, add(y, k2, h / 2), None)
            k4 = self._rhs(t + h, add(y, k3, h), None)
            y_next = jax.tree_util.tree_map(lambda y0, a, b, c, d: y0 + h / 6 * (a + 2 * b + 2 * c + d),
                                            y, k1, k2, k3, k4)
            return y_next, y_next

        @jax.jit
        def solve():
            times = self.tf + h * jnp.arange(n_steps)
            _, ys = jax.lax.scan(rk4, y_f, times)
            ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), y_f, ys)
            grid = self.tf + h * jnp.arange(n_steps + 1)
            slopes = jax.vmap(lambda t, y: self._rhs(t, y, None))(grid, ys)
            flip = lambda tree: jax.tree_util.tree_map(lambda a: a[::-1], tree)  # increasing time
            return grid[::-1], flip(ys), flip(slopes)

        grid, ys, slopes = solve()
        if not all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree_util.tree_leaves(ys)):
            raise ParameterError(
                f"{_label(self)}: the Riccati equation diverged with n_steps={n_steps} RK4 steps over "
                f"[{self.t0}, {self.tf}]; the problem is stiff for this step size, raise n_steps"
            )
        return grid, ys, slopes

    def riccati(self, t) -> tuple[jax.Array, jax.Array]:
        """(S(t), s(t)): the quadratic and linear parts of the cost-to-go at time t (cubic Hermite between nodes)."""
        return self._riccati_jit(jnp.asarray(t, jnp.float64))

    def _riccati(self, t):
        grid, ys, slopes = self._solution
        t = jnp.clip(jnp.asarray(t, jnp.float64), self.t0, self.tf)
        k = jnp.clip(jnp.searchsorted(grid, t, side="right") - 1, 0, grid.size - 2)
        h = grid[k + 1] - grid[k]
        th = (t - grid[k]) / h
        h00, h10 = 2 * th**3 - 3 * th**2 + 1, th**3 - 2 * th**2 + th
        h01, h11 = -2 * th**3 + 3 * th**2, th**3 - th**2
        return jax.tree_util.tree_map(
            lambda y, f: h00 * y[k] + h10 * h * f[k] + h01 * y[k + 1] + h11 * h * f[k + 1], ys, slopes)

    def gain(self, t) -> jax.Array:
        """K(t) = R^-1 (B'S + N')."""
        return self._gain_jit(jnp.asarray(t, jnp.float64))

    def _gain(self, t):
        t = jnp.clip(t, self.t0, self.tf)
        S, _ = self._riccati(t)
        _, B, _ = self._linear(t)
        return jnp.linalg.solve(self._R(t), B.T @ S + self._N(t).T)

    def _control(self, time, state, x, **params):
        t = jnp.clip(jnp.asarray(time, jnp.float64), self.t0, self.tf)
        S, s = self._riccati(t)
        _, B, _ = self._linear(t)
        R, N = self._R(t), self._N(t)
        dx, du = self._deviations(t)
        x_bar = jnp.reshape(x, (self.n,)) - self._x0(t)
        K = jnp.linalg.solve(R, B.T @ S + N.T)
        feedforward = du - jnp.linalg.solve(R, B.T @ s - N.T @ dx)
        return self._u0(t) - K @ x_bar + feedforward
