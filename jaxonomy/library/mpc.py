"""Linear model predictive control on a native JAX QP solver (or OSQP).

Every `dt` the block solves, for the measured state x0,

```
minimize    sum_{k=1..N} (x_k - r_k)' Q_k (x_k - r_k) + sum_{k=0..N-1} (u_k - v_k)' R (u_k - v_k)
subject to  x_{k+1} = Ad x_k + Bd u_k,   lbu <= u_k <= ubu,   lbx <= x_k <= ubx (k = 1..N)
```
with Q_k = Q for k < N and Q_N = QN (Q by default), r the state reference
and v the input reference. The QP is condensed (the inputs are the only
unknowns) and solved by `jaxonomy.optimization.solve_qp`, an interior point
method that runs inside the compiled simulation and is differentiable (so
`jax.grad` of a closed-loop cost with respect to Q, R, the model or the
references works). `backend="osqp"` calls OSQP through `jax.pure_callback`
instead (not differentiable).

The first input of the plan, u_0, is held on the output over [t_n, t_n + dt).
The whole optimal input sequence is kept in the discrete state, which is
what `warm_start=True` starts the next solve from (shifted by one step).
"""

from __future__ import annotations

import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..analysis.discretize import discretize_matrices
from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..optimization.qp import solve_qp
from ..framework.errors import block_label as _label

__all__ = ["LinearDiscreteTimeMPC", "LinearDiscreteTimeMPC_OSQP", "condensed_mpc_qp"]

_BACKENDS = ("native", "osqp")
_DISCRETIZATIONS = ("euler", "zoh", "none")


def _system_matrices(label: str, lin_sys: Any) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(A, B, dt or None) of an LTISystem, a LinearizedSystem, a dict or an (A, B) pair."""
    dt = None
    if isinstance(lin_sys, dict):
        A, B = lin_sys.get("A"), lin_sys.get("B")
    elif isinstance(lin_sys, (tuple, list)) and len(lin_sys) == 2:
        A, B = lin_sys
    elif hasattr(lin_sys, "get_parameter") and "A" in getattr(lin_sys, "dynamic_parameters", {}):
        A, B = lin_sys.get_parameter("A"), lin_sys.get_parameter("B")
    elif hasattr(lin_sys, "A") and hasattr(lin_sys, "B"):
        A, B = lin_sys.A, lin_sys.B
        dt = getattr(lin_sys, "dt", None)
    else:
        raise ParameterError(
            f"{label}: lin_sys={lin_sys!r} is not a linear system; pass an LTISystem, a LinearizedSystem, "
            "a dict {'A': ..., 'B': ...} or a pair (A, B)"
        )
    if A is None or B is None:
        raise ParameterError(f"{label}: lin_sys needs both 'A' and 'B'")
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim < 2:
        B = B.reshape(A.shape[0], -1)
    if A.shape[0] != A.shape[1] or B.shape[0] != A.shape[0]:
        raise ParameterError(f"{label}: lin_sys has A {A.shape} and B {B.shape}; A must be (n, n) and B (n, m)")
    return A, B, dt


def _square(label: str, name: str, value: Any, size: int) -> np.ndarray:
    M = np.asarray(value, dtype=float)
    if M.ndim == 0:
        M = M * np.eye(size)
    elif M.ndim == 1 and M.size == size:
        M = np.diag(M)
    if M.shape != (size, size):
        raise ParameterError(f"{label}: {name} has shape {M.shape}; it must be ({size}, {size}) (or its diagonal)")
    return M


def _bound(label: str, name: str, value: Any, size: int, default: float) -> np.ndarray:
    v = np.full(size, default) if value is None else np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(v, (size,)).astype(float).copy()
    except ValueError:
        raise ParameterError(f"{label}: {name} has shape {v.shape}; give a scalar or {size} values") from None


def _trajectory(value, N: int, size: int):
    """A reference as (N, size): a constant vector is repeated, a trajectory is kept."""
    value = jnp.asarray(value, jnp.float64)
    if value.size == size:
        return jnp.broadcast_to(jnp.reshape(value, (size,)), (N, size))
    return jnp.reshape(value, (N, size))


def condensed_mpc_qp(Ad, Bd, Q, QN, R, N: int, x0, x_ref, u_ref):
    """The condensed MPC cost: (P, q, Sx, Su) with X = Sx x0 + Su U, X = [x_1..x_N], U = [u_0..u_{N-1}].

    The cost is 0.5 U'P U + q'U (plus a constant); `x_ref` and `u_ref` are
    (N, n) and (N, m) trajectories. Traceable and differentiable.
    """
    n, m = Bd.shape
    powers = jax.lax.scan(lambda M, _: (Ad @ M, M), jnp.eye(n), None, length=N + 1)[1]  # Ad^0 .. Ad^N
    Sx = jnp.reshape(powers[1:], (N * n, n))
    AB = powers[:N] @ Bd  # Ad^k Bd, k = 0..N-1
    i = jnp.arange(N)[:, None]
    j = jnp.arange(N)[None, :]
    blocks = jnp.where((i >= j)[:, :, None, None], AB[jnp.clip(i - j, 0, N - 1)], 0.0)  # (N, N, n, m)
    Su = jnp.transpose(blocks, (0, 2, 1, 3)).reshape(N * n, N * m)
    weights = jnp.concatenate([jnp.broadcast_to(Q, (N - 1, n, n)), QN[None]], axis=0)
    Qbar = jax.scipy.linalg.block_diag(*[weights[k] for k in range(N)])
    Rbar = jnp.kron(jnp.eye(N), R)
    free = Sx @ x0 - jnp.reshape(x_ref, (N * n,))
    P = Su.T @ Qbar @ Su + Rbar
    P = 0.5 * (P + P.T)
    q = Su.T @ (Qbar @ free) - Rbar @ jnp.reshape(u_ref, (N * m,))
    return 2.0 * P, 2.0 * q, Sx, Su


# -- OSQP through a host callback ----------------------------------------------------
def _osqp_solve_host(settings: dict):
    def solve(P, q, C, l, u, x0):
        import osqp
        import scipy.sparse as sp

        P, q, C, l, u, x0 = (np.asarray(a, dtype=float) for a in (P, q, C, l, u, x0))
        prob = osqp.OSQP()
        prob.setup(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(C), l, u, **settings)
        if np.all(np.isfinite(x0)):
            prob.warm_start(x=x0)
        res = prob.solve(raise_error=False)
        ok = res.info.status_val in (1, 2)  # solved, solved inaccurate
        x = np.where(np.isfinite(res.x), res.x, 0.0) if res.x is not None else np.zeros_like(q)
        return x.astype(np.float64), np.asarray(ok)

    return solve


def _osqp_available() -> bool:
    try:
        import osqp  # noqa: F401
    except ImportError:
        return False
    return True


@block_info(
    category="control",
    summary="Linear MPC: a constrained finite-horizon QP solved every dt; outputs the first input.",
    description=(
        "Model predictive control of a linear plant x' = A x + B u, discretised with period dt (forward Euler "
        "by default, as the plant's model; 'zoh' for the exact hold). Every dt it minimises "
        "sum_{k=1..N} (x_k - x_ref)' Q (x_k - x_ref) + sum_{k=0..N-1} (u_k - u_ref)' R (u_k - u_ref) (QN on "
        "x_N) subject to input bounds lbu <= u <= ubu and optional state bounds lbx <= x_k <= ubx, and holds "
        "the first optimal input until the next sample. The default backend is a native JAX interior-point QP "
        "solver that runs inside the compiled simulation and is differentiable (jax.grad through the closed "
        "loop with respect to Q, R, the model and the references); backend='osqp' uses OSQP through "
        "jax.pure_callback (needs the osqp package; not differentiable). Q, R, QN, the bounds and the "
        "references are dynamic parameters: changing them does not recompile. With reference_input=True a "
        "second input port carries the state reference (a vector, or an (N, n) trajectory) at run time."
    ),
    parameters={
        "lin_sys": ParamDoc("The plant model: an LTISystem, a LinearizedSystem, {'A': ..., 'B': ...} or (A, B); "
                            "continuous unless discretization='none' or the LinearizedSystem has dt.", type="any"),
        "Q": ParamDoc("State weight, (n, n) or its diagonal.", type="array"),
        "R": ParamDoc("Input weight, (m, m) or its diagonal; positive definite.", type="array"),
        "N": ParamDoc("Prediction horizon in samples.", type="int"),
        "dt": ParamDoc("Sample period (also the discretisation step).", unit="s"),
        "x_ref": ParamDoc("State reference: (n,) constant or an (N, n) trajectory for x_1..x_N; zeros when None.",
                          type="array"),
        "lbu": ParamDoc("Lower input bound, scalar or (m,); -inf for none."),
        "ubu": ParamDoc("Upper input bound, scalar or (m,); inf for none."),
        "warm_start": ParamDoc("Start each solve from the previous optimal sequence, shifted by one sample."),
        "lbx": ParamDoc("Lower state bound, scalar or (n,), on x_1..x_N; None for none.", type="array"),
        "ubx": ParamDoc("Upper state bound, scalar or (n,), on x_1..x_N; None for none.", type="array"),
        "QN": ParamDoc("Terminal weight on x_N, (n, n) or its diagonal; Q when None.", type="array"),
        "u_ref": ParamDoc("Input reference: (m,) or (N, m); zeros when None.", type="array"),
        "discretization": ParamDoc("How the continuous model is discretised.", choices=_DISCRETIZATIONS),
        "backend": ParamDoc("QP solver.", choices=_BACKENDS),
        "reference_input": ParamDoc("Add input port 1 (x_ref) that overrides the x_ref parameter."),
        "max_iter": ParamDoc("Iteration limit of the native QP solver.", type="int"),
        "tol": ParamDoc("Tolerance of the native QP solver (scaled residuals)."),
        "osqp_settings": ParamDoc("Settings passed to OSQP (backend='osqp'); defaults eps_abs=eps_rel=1e-8, "
                                  "polishing off (with polishing OSQP may print a note on stdout, which would "
                                  "corrupt a stdio MCP session).", type="dict"),
    },
    inputs=[PortDoc("x", "Measured state x0, (n,)."),
            PortDoc("x_ref", "State reference (only with reference_input=True): (n,) or (N, n).")],
    outputs=[PortDoc("u0", "First optimal input, held over each sample.", shape="(m,)")],
    differentiable=True,
    example="LinearDiscreteTimeMPC({'A': [[0, 1], [0, 0]], 'B': [[0], [1]]}, Q=[1, 1], R=[0.1], N=10, dt=0.1, "
            "lbu=-1.0, ubu=1.0)",
    example_args={"lin_sys": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]]}, "Q": [1.0, 1.0], "R": [0.1],
                  "N": 10, "dt": 0.1},
)
class LinearDiscreteTimeMPC(LeafSystem):
    def __init__(self, lin_sys, Q, R, N, dt, x_ref=None, lbu=-np.inf, ubu=np.inf, name=None, warm_start=False, *,
                 lbx=None, ubx=None, QN=None, u_ref=None, discretization="euler", backend="native",
                 reference_input=False, max_iter=50, tol=1e-9, osqp_settings=None, **kwargs):
        super().__init__(name=name, **kwargs)
        label = _label(self)
        A, B, sys_dt = _system_matrices(label, lin_sys)
        n, m = B.shape
        N = int(N)
        if N < 1:
            raise ParameterError(f"{label}: N={N} must be a positive number of samples")
        if not float(dt) > 0:
            raise ParameterError(f"{label}: dt={dt!r} must be a positive sample period")
        if discretization not in _DISCRETIZATIONS:
            raise ParameterError(f"{label}: discretization={discretization!r} is not one of {_DISCRETIZATIONS}")
        if sys_dt is not None:
            if abs(float(sys_dt) - float(dt)) > 1e-12 * float(dt):
                raise ParameterError(f"{label}: lin_sys is discrete with dt={sys_dt}, but the MPC has dt={dt}")
            discretization = "none"
        if backend not in _BACKENDS:
            raise ParameterError(f"{label}: backend={backend!r} is not one of {_BACKENDS}")
        if backend == "osqp" and not _osqp_available():
            raise ParameterError(f"{label}: backend='osqp' needs the osqp package; install it with "
                                 "`pip install osqp` (or jaxonomy[mpc]), or use backend='native'")
        Q = _square(label, "Q", Q, n)
        R = _square(label, "R", R, m)
        if np.any(np.linalg.eigvalsh(0.5 * (R + R.T)) <= 0):
            raise ParameterError(f"{label}: R={R.tolist()} must be positive definite")
        QN = Q if QN is None else _square(label, "QN", QN, n)
        lbu, ubu = _bound(label, "lbu", lbu, m, -np.inf), _bound(label, "ubu", ubu, m, np.inf)
        if np.any(lbu > ubu):
            raise ParameterError(f"{label}: lbu={lbu.tolist()} is above ubu={ubu.tolist()}")
        self._state_bounds = lbx is not None or ubx is not None
        self.n, self.m, self.N = n, m, N
        self._warm = bool(warm_start)
        self._backend = backend
        self._discretization = discretization
        self._max_iter, self._tol = int(max_iter), float(tol)
        self._osqp_settings = {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": False, "verbose": False,
                               "max_iter": 20000, **(osqp_settings or {})}
        self.declare_static_parameters(N=N, dt=float(dt), warm_start=self._warm, backend=backend,
                                       discretization=discretization)
        x_ref = np.zeros(n) if x_ref is None else np.asarray(x_ref, dtype=float)
        u_ref = np.zeros(m) if u_ref is None else np.asarray(u_ref, dtype=float)
        for pname, value, size in (("x_ref", x_ref, n), ("u_ref", u_ref, m)):
            if value.size not in (size, N * size):
                raise ParameterError(f"{label}: {pname} has {value.size} values; give {size} or {N}x{size}")
        for pname, value in (("A", A), ("B", B), ("Q", Q), ("R", R), ("QN", QN), ("x_ref", x_ref),
                             ("u_ref", u_ref), ("lbu", lbu), ("ubu", ubu)):
            self.declare_dynamic_parameter(pname, value)
        if self._state_bounds:
            self.declare_dynamic_parameter("lbx", _bound(label, "lbx", lbx, n, -np.inf))
            self.declare_dynamic_parameter("ubx", _bound(label, "ubx", ubx, n, np.inf))
            if np.any(self.get_parameter("lbx") > self.get_parameter("ubx")):
                raise ParameterError(f"{label}: lbx is above ubx")
        self.declare_input_port(name="x")
        if reference_input:
            self.declare_input_port(name="x_ref")
        self.declare_discrete_state(default_value={"u_opt": jnp.zeros((N, m)), "converged": jnp.asarray(True)})
        self.declare_periodic_update(self._update, period=float(dt), offset=0.0)
        self.declare_output_port(lambda time, state, *inputs, **params: state.discrete_state["u_opt"][0],
                                 name="u0", requires_inputs=False)

    # -- the QP ---------------------------------------------------------------------
    def _model(self, params):
        A, B, dt = params["A"], params["B"], self.get_parameter("dt")
        if self._discretization == "none":
            return A, B
        n, m = B.shape
        Ad, Bd, _, _ = discretize_matrices(A, B, jnp.zeros((1, n)), jnp.zeros((1, m)), dt, self._discretization)
        return Ad, Bd

    def qp_matrices(self, x0, params: dict, x_ref=None):
        """(P, q, G, h, lb, ub) of the QP at state x0 (G, h are None without state bounds)."""
        N, n, m = self.N, self.n, self.m
        Ad, Bd = self._model(params)
        r = _trajectory(params["x_ref"] if x_ref is None else x_ref, N, n)
        v = _trajectory(params["u_ref"], N, m)
        P, q, Sx, Su = condensed_mpc_qp(Ad, Bd, params["Q"], params["QN"], params["R"], N, x0, r, v)
        lb = jnp.tile(params["lbu"], N)
        ub = jnp.tile(params["ubu"], N)
        G = h = None
        if self._state_bounds:
            free = Sx @ x0
            G = jnp.concatenate([Su, -Su])
            h = jnp.concatenate([jnp.tile(params["ubx"], N) - free, free - jnp.tile(params["lbx"], N)])
        return P, q, G, h, lb, ub

    def _update(self, time, state, x, *rest, **params):
        x0 = jnp.reshape(jnp.asarray(x, jnp.float64), (self.n,))
        x_ref = rest[0] if rest else None
        P, q, G, h, lb, ub = self.qp_matrices(x0, params, x_ref)
        start = None
        if self._warm:
            prev = state.discrete_state["u_opt"]
            start = jnp.clip(jnp.concatenate([prev[1:], prev[-1:]]).reshape(-1), lb, ub)
        if self._backend == "native":
            sol = solve_qp(P, q, G, h, lb=lb, ub=ub, x0=start, max_iter=self._max_iter, tol=self._tol)
            u, ok = sol.x, sol.converged
        else:
            u, ok = self._solve_osqp(P, q, G, h, lb, ub, start)
        return {"u_opt": jnp.reshape(u, (self.N, self.m)), "converged": ok}

    def _solve_osqp(self, P, q, G, h, lb, ub, start):
        Nm = self.N * self.m
        C = jnp.eye(Nm)
        lo, hi = lb, ub
        if G is not None:
            k = G.shape[0] // 2
            C = jnp.concatenate([C, G[:k]])
            lo = jnp.concatenate([lo, -h[k:]])
            hi = jnp.concatenate([hi, h[:k]])
        x0 = jnp.full((Nm,), jnp.nan) if start is None else start
        u, ok = _osqp_call(self, P, q, C, lo, hi, x0)
        # OSQP meets the bounds to its tolerance; the held input must never exceed them.
        return jnp.clip(u, lb, ub), ok


def _osqp_call(block, P, q, C, lo, hi, x0):
    host = _osqp_solve_host(block._osqp_settings)
    shapes = (jax.ShapeDtypeStruct(q.shape, jnp.float64), jax.ShapeDtypeStruct((), jnp.bool_))

    @jax.custom_jvp
    def call(P, q, C, lo, hi, x0):
        return jax.pure_callback(host, shapes, P, q, C, lo, hi, x0, vmap_method="sequential")

    @call.defjvp
    def _no_derivative(primals, tangents):
        raise ParameterError(
            f"{_label(block)}: backend='osqp' is not differentiable; use backend='native' to differentiate "
            "through the MPC"
        )

    return call(P, q, C, lo, hi, x0)


@block_info(
    category="control",
    summary="Deprecated alias of LinearDiscreteTimeMPC(..., backend='osqp').",
    description=(
        "LinearDiscreteTimeMPC with the OSQP backend selected (OSQP through jax.pure_callback). Kept for "
        "existing models; it warns with DeprecationWarning. Use LinearDiscreteTimeMPC(..., backend='osqp')."
    ),
    parameters={
        "lin_sys": ParamDoc("The plant model, as for LinearDiscreteTimeMPC.", type="any"),
        "Q": ParamDoc("State weight.", type="array"),
        "R": ParamDoc("Input weight.", type="array"),
        "N": ParamDoc("Prediction horizon in samples.", type="int"),
        "dt": ParamDoc("Sample period.", unit="s"),
        "x_ref": ParamDoc("State reference.", type="array"),
        "lbu": "Lower input bound.",
        "ubu": "Upper input bound.",
        "warm_start": "Warm-start OSQP from the previous solution.",
    },
    inputs=[PortDoc("x", "Measured state.")],
    outputs=[PortDoc("u0", "First optimal input, held over each sample.")],
    differentiable=False,
    example="LinearDiscreteTimeMPC_OSQP({'A': [[0, 1], [0, 0]], 'B': [[0], [1]]}, Q=[1, 1], R=[0.1], N=10, "
            "dt=0.1)",
    example_args={"lin_sys": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]]}, "Q": [1.0, 1.0], "R": [0.1],
                  "N": 10, "dt": 0.1},
)
class LinearDiscreteTimeMPC_OSQP(LinearDiscreteTimeMPC):
    def __init__(self, lin_sys, Q, R, N, dt, x_ref=None, lbu=-np.inf, ubu=np.inf, name=None, warm_start=False,
                 **kwargs):
        warnings.warn("LinearDiscreteTimeMPC_OSQP is deprecated; use LinearDiscreteTimeMPC(..., backend='osqp')",
                      DeprecationWarning, stacklevel=2)
        kwargs["backend"] = "osqp"
        super().__init__(lin_sys, Q, R, N, dt, x_ref=x_ref, lbu=lbu, ubu=ubu, name=name, warm_start=warm_start,
                         **kwargs)
