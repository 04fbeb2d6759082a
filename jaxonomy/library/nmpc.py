"""Nonlinear model predictive control, solved natively in JAX.

Every `dt` the block solves the optimal control problem of
`jaxonomy.optimization.trajopt` from the measured state x_0,

```
minimize    sum_{k<N} |x_k - r_k|_Q^2 + |u_k - v_k|_R^2 + |x_N - r_N|_QN^2
subject to  x_{k+1} = F(x_k, u_k),  lb_u <= u_k <= ub_u  (and lb_x <= x_k <= ub_x)
```
with the Gauss-Newton SQP of `jaxonomy.optimization.sqp` (each iteration a
QP of the native interior point solver), inside the compiled simulation. The
first optimal input is held on the output over [t_n, t_n + dt). With
`warm_start=True` each solve starts from the previous solution shifted by one
interval; otherwise from `u_optvars_0` (and its state rollout).

Three transcriptions, one block each: `DirectShootingNMPC` (inputs only,
`nh` RK4 steps per interval), `DirectTranscriptionNMPC` (states and inputs,
dynamics as equality constraints, state bounds), `HermiteSimpsonNMPC`
(collocation with inputs linear between knots).

Inputs: (0) x_0 (nx,), (1) x_ref, (nx,) or (N+1, nx), (2) u_ref, (nu,) or
(N, nu). Output: u_opt (nu,).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..optimization.plant import plant_functions
from ..optimization.trajopt import TrajectoryProblem
from ..framework.errors import block_label as _label
from .mpc import _square

__all__ = ["NonlinearMPCBase", "DirectShootingNMPC", "DirectTranscriptionNMPC", "HermiteSimpsonNMPC"]

_SOLVERS = ("native", "ipopt")


def _bounds(label, name, value, size, default):
    v = np.full(size, default) if value is None else np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(v, (size,)).astype(float).copy()
    except ValueError:
        raise ParameterError(f"{label}: {name} has shape {v.shape}; give a scalar or {size} values") from None


class NonlinearMPCBase(LeafSystem):
    """Shared machinery of the NMPC blocks; `method` picks the transcription."""

    method = "transcription"

    def __init__(self, plant, Q, QN, R, N, dt, lb_u=None, ub_u=None, lb_x=None, ub_x=None, nh=1,
                 u_optvars_0=None, x_optvars_0=None, warm_start=False, solver="native", max_iter=30, tol=1e-6,
                 name=None, **kwargs):
        super().__init__(name=name, **kwargs)
        label = _label(self)
        if solver not in _SOLVERS:
            raise ParameterError(f"{label}: solver={solver!r} is not one of {_SOLVERS}")
        if solver == "ipopt":
            _require_ipopt(label)
        fns = plant_functions(plant)
        nx = fns.nx
        R = np.asarray(R, dtype=float)
        nu = 1 if R.ndim == 0 else R.shape[0]
        Q, R = _square(label, "Q", Q, nx), _square(label, "R", R, nu)
        QN = Q if QN is None else _square(label, "QN", QN, nx)
        state_bounds = lb_x is not None or ub_x is not None
        self.problem = TrajectoryProblem(lambda x, u: fns.f(x, u), nx, nu, int(N), float(dt), self.method, int(nh),
                                         state_bounds=state_bounds)
        self.nx, self.nu, self.N = nx, nu, int(N)
        self._warm, self._max_iter, self._tol = bool(warm_start), int(max_iter), float(tol)
        lb_u, ub_u = _bounds(label, "lb_u", lb_u, nu, -np.inf), _bounds(label, "ub_u", ub_u, nu, np.inf)
        lb_x, ub_x = _bounds(label, "lb_x", lb_x, nx, -np.inf), _bounds(label, "ub_x", ub_x, nx, np.inf)
        if np.any(lb_u > ub_u) or np.any(lb_x > ub_x):
            raise ParameterError(f"{label}: a lower bound is above its upper bound (lb_u={lb_u.tolist()}, "
                                 f"ub_u={ub_u.tolist()}, lb_x={lb_x.tolist()}, ub_x={ub_x.tolist()})")
        guess = np.zeros(nu) if u_optvars_0 is None else np.asarray(u_optvars_0, dtype=float)
        if guess.size not in (nu, self.problem.n_knots_u * nu, self.N * nu):
            raise ParameterError(f"{label}: u_optvars_0 has {guess.size} values; give {nu} or "
                                 f"{self.problem.n_knots_u}x{nu}")
        self._state_guess = x_optvars_0 is not None
        if self._state_guess:
            xg = np.asarray(x_optvars_0, dtype=float)
            if self.method == "shooting" or xg.size not in (nx, (self.N + 1) * nx):
                raise ParameterError(f"{label}: x_optvars_0 has {xg.size} values; give {nx} or {self.N + 1}x{nx} "
                                     "(transcription and collocation only)")
            self.declare_dynamic_parameter("x_optvars_0", xg)
        self.declare_static_parameters(N=self.N, dt=float(dt), nh=int(nh), warm_start=self._warm, solver=solver)
        for pname, value in (("Q", Q), ("QN", QN), ("R", R), ("lb_u", lb_u), ("ub_u", ub_u), ("lb_x", lb_x),
                             ("ub_x", ub_x), ("u_optvars_0", guess)):
            self.declare_dynamic_parameter(pname, value)
        self.declare_input_port(name="x_0")
        self.declare_input_port(name="x_ref")
        self.declare_input_port(name="u_ref")
        self.declare_discrete_state(default_value={
            "z": jnp.zeros(self.problem.num_variables), "k": jnp.asarray(0, jnp.int64),
            "converged": jnp.asarray(True), "iterations": jnp.asarray(0, jnp.int64)})
        self.declare_periodic_update(self._update, period=float(dt), offset=0.0)
        self.declare_output_port(self._output, name="u_opt", requires_inputs=False)

    def _output(self, time, state, *inputs, **params):
        ds = state.discrete_state
        U = self.problem.split(ds["z"])[1]
        return jnp.where(ds["k"] > 0, U[0], 0.0)

    def _cold_guess(self, x0, params):
        U0 = jnp.clip(self.problem.input_rows(params["u_optvars_0"], "u_optvars_0"), params["lb_u"], params["ub_u"])
        z = self.problem.initial_guess(x0, U0, params["lb_x"], params["ub_x"])
        if self._state_guess:  # the given state trajectory instead of the rollout (x_0 is the measurement)
            X = jnp.broadcast_to(jnp.asarray(params["x_optvars_0"]).reshape(-1, self.nx), (self.N + 1, self.nx))
            z = jnp.concatenate([X.at[0].set(x0).reshape(-1), U0.reshape(-1)])
        return z

    def _shifted(self, z, x0):
        X, U = self.problem.split(z)
        U = jnp.concatenate([U[1:], U[-1:]])
        if X is None:
            return U.reshape(-1)
        X = jnp.concatenate([x0[None], X[2:], X[-1:]])
        return jnp.concatenate([X.reshape(-1), U.reshape(-1)])

    def _update(self, time, state, x0, x_ref, u_ref, **params):
        ds = state.discrete_state
        x0 = jnp.reshape(jnp.asarray(x0, jnp.float64), (self.nx,))
        z0 = self._cold_guess(x0, params)
        if self._warm:
            z0 = jnp.where(ds["k"] > 0, self._shifted(ds["z"], x0), z0)
        z, sol = self.problem.solve(x0, x_ref, u_ref, params["Q"], params["QN"], params["R"], params["lb_u"],
                                    params["ub_u"], params["lb_x"], params["ub_x"], z0, max_iter=self._max_iter,
                                    tol=self._tol)
        return {"z": z, "k": ds["k"] + 1, "converged": sol.converged, "iterations": sol.iterations}


def _require_ipopt(label: str) -> None:
    try:
        import cyipopt  # noqa: F401
    except ImportError:
        raise ParameterError(
            f"{label}: solver='ipopt' needs cyipopt, which is not installed; install it with "
            "`pip install cyipopt` (or `conda install -c conda-forge cyipopt`, which brings IPOPT), or use "
            "solver='native', the built-in SQP solver"
        ) from None
    raise ParameterError(f"{label}: solver='ipopt' is not wired up in this version; use solver='native'")


_COMMON_DOCS = {
    "plant": ParamDoc("The plant block: continuous state and one input port (u, a vector of length nu).",
                      type="any"),
    "Q": ParamDoc("State weight, (nx, nx) or its diagonal.", type="array"),
    "QN": ParamDoc("Terminal state weight on x_N; Q when None.", type="array"),
    "R": ParamDoc("Input weight, (nu, nu) or its diagonal; its size sets nu.", type="array"),
    "N": ParamDoc("Horizon in intervals.", type="int"),
    "dt": ParamDoc("Interval length and control period.", unit="s"),
    "lb_u": ParamDoc("Lower input bound, scalar or (nu,); None for none.", type="array"),
    "ub_u": ParamDoc("Upper input bound, scalar or (nu,); None for none.", type="array"),
    "u_optvars_0": ParamDoc("Initial guess of the inputs, (nu,) or per interval; zeros when None.", type="array"),
    "warm_start": ParamDoc("Start each solve from the previous solution shifted by one interval."),
    "solver": ParamDoc("'native' (Gauss-Newton SQP in JAX) or 'ipopt' (needs cyipopt).", choices=_SOLVERS),
    "max_iter": ParamDoc("SQP iteration limit per solve.", type="int"),
    "tol": ParamDoc("SQP tolerance on the step and the constraint violation."),
}
_STATE_BOUND_DOCS = {
    "lb_x": ParamDoc("Lower state bound on x_1..x_N, scalar or (nx,); None for none.", type="array"),
    "ub_x": ParamDoc("Upper state bound on x_1..x_N, scalar or (nx,); None for none.", type="array"),
}
_NH_DOC = {"nh": ParamDoc("RK4 steps per interval (input held).", type="int")}
_X_GUESS_DOC = {"x_optvars_0": ParamDoc("Initial guess of the states, (nx,) or (N+1, nx); the rollout of "
                                        "u_optvars_0 when None.", type="array")}
_PORTS = dict(
    inputs=[PortDoc("x_0", "Measured state, (nx,)."),
            PortDoc("x_ref", "State reference, (nx,) or (N+1, nx)."),
            PortDoc("u_ref", "Input reference, (nu,) or (N, nu).")],
    outputs=[PortDoc("u_opt", "First optimal input, held over each interval.", shape="(nu,)")],
)


@block_info(
    category="control",
    summary="Nonlinear MPC by direct (single) shooting, solved in JAX.",
    description=(
        "Optimises the N inputs of the horizon; the states are the RK4 rollout (nh steps per interval, input "
        "held). Input bounds only. Solved every dt by a Gauss-Newton SQP on the native QP solver, inside the "
        "compiled simulation; the first input is held on the output until the next solve."
    ),
    parameters={**_COMMON_DOCS, **_NH_DOC},
    **_PORTS,
    differentiable=False,
    mcp=False,
    example="DirectShootingNMPC(pendulum, Q=[10.0, 1.0], QN=[100.0, 10.0], R=[0.01], N=30, nh=2, dt=0.1, "
            "lb_u=-4.0, ub_u=4.0, warm_start=True)",
)
class DirectShootingNMPC(NonlinearMPCBase):
    method = "shooting"

    def __init__(self, plant, Q, QN, R, N, nh, dt, lb_u=None, ub_u=None, u_optvars_0=None, name=None,
                 warm_start=False, solver="native", max_iter=30, tol=1e-6, **kwargs):
        super().__init__(plant, Q, QN, R, N, dt, lb_u=lb_u, ub_u=ub_u, nh=nh, u_optvars_0=u_optvars_0,
                         warm_start=warm_start, solver=solver, max_iter=max_iter, tol=tol, name=name, **kwargs)


@block_info(
    category="control",
    summary="Nonlinear MPC by direct multiple-shooting transcription (states and inputs), solved in JAX.",
    description=(
        "Optimises states and inputs of the horizon together; the dynamics (nh RK4 steps per interval, input "
        "held) are equality constraints, so state bounds are allowed and unstable plants are handled well. "
        "Solved every dt by a Gauss-Newton SQP on the native QP solver, inside the compiled simulation."
    ),
    parameters={**_COMMON_DOCS, **_NH_DOC, **_STATE_BOUND_DOCS, **_X_GUESS_DOC},
    **_PORTS,
    differentiable=False,
    mcp=False,
    example="DirectTranscriptionNMPC(pendulum, Q=[10.0, 1.0], QN=[100.0, 10.0], R=[0.01], N=30, nh=2, dt=0.1, "
            "lb_u=-4.0, ub_u=4.0, lb_x=[-10.0, -8.0], ub_x=[10.0, 8.0])",
)
class DirectTranscriptionNMPC(NonlinearMPCBase):
    method = "transcription"

    def __init__(self, plant, Q, QN, R, N, nh, dt, lb_x=None, ub_x=None, lb_u=None, ub_u=None, x_optvars_0=None,
                 u_optvars_0=None, name=None, warm_start=False, solver="native", max_iter=30, tol=1e-6, **kwargs):
        super().__init__(plant, Q, QN, R, N, dt, lb_u=lb_u, ub_u=ub_u, lb_x=lb_x, ub_x=ub_x, nh=nh,
                         u_optvars_0=u_optvars_0, x_optvars_0=x_optvars_0, warm_start=warm_start, solver=solver,
                         max_iter=max_iter, tol=tol, name=name, **kwargs)


@block_info(
    category="control",
    summary="Nonlinear MPC by Hermite-Simpson collocation, solved in JAX.",
    description=(
        "Optimises states and inputs at N+1 knots; the dynamics are Hermite-Simpson defects (cubic states, "
        "inputs linear between knots), equality constraints of a Gauss-Newton SQP on the native QP solver. "
        "State bounds are allowed. The held output is the input at the first knot."
    ),
    parameters={**_COMMON_DOCS, **_STATE_BOUND_DOCS, **_X_GUESS_DOC},
    **_PORTS,
    differentiable=False,
    mcp=False,
    example="HermiteSimpsonNMPC(pendulum, Q=[10.0, 1.0], QN=[100.0, 10.0], R=[0.01], N=30, dt=0.1, lb_u=-4.0, "
            "ub_u=4.0)",
)
class HermiteSimpsonNMPC(NonlinearMPCBase):
    method = "hermite_simpson"

    def __init__(self, plant, Q, QN, R, N, dt, lb_x=None, ub_x=None, lb_u=None, ub_u=None, x_optvars_0=None,
                 u_optvars_0=None, name=None, warm_start=False, solver="native", max_iter=30, tol=1e-6, **kwargs):
        super().__init__(plant, Q, QN, R, N, dt, lb_u=lb_u, ub_u=ub_u, lb_x=lb_x, ub_x=ub_x, nh=1,
                         u_optvars_0=u_optvars_0, x_optvars_0=x_optvars_0, warm_start=warm_start, solver=solver,
                         max_iter=max_iter, tol=tol, name=name, **kwargs)
