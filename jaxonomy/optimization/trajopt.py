"""Open-loop trajectory optimisation (`jx.trajopt`): direct shooting, direct
transcription and Hermite-Simpson collocation, solved natively in JAX.

```
minimize    sum_{k<N} |x_k - r_k|_Q^2 + |u_k - v_k|_R^2 + |x_N - r_N|_QN^2
subject to  x_0 = x0,  x_{k+1} = F(x_k, u_k),  lb_u <= u_k <= ub_u,  lb_x <= x_k <= ub_x (k >= 1)
```
F integrates the plant over one interval `dt`: `nh` RK4 steps with the input
held (shooting and transcription), or the Hermite-Simpson defect with inputs
linear between knots (collocation). Shooting optimises the inputs only and
cannot bound the states; the other two optimise states and inputs together
with the dynamics as equality constraints. The problem is solved by the
Gauss-Newton SQP of `jaxonomy.optimization.sqp`, so a call is a pure JAX
function (jit-able; the NMPC blocks run it inside the simulation).

```python
import jax.numpy as jnp
from jaxonomy.optimization import trajopt

def pendulum(x, u):  # x = [angle, rate], u = [torque]; or pass a block with one input port
    return jnp.array([x[1], -9.81 * jnp.sin(x[0]) + u[0]])

res = trajopt(pendulum, x0=[0.0, 0.0], N=40, dt=0.1, Q=[1.0, 0.1], QN=[100.0, 10.0], R=[0.01],
              x_ref=[3.14159, 0.0], lb_u=-4.0, ub_u=4.0, u_init=[0.5])
res.u[0], res.x[-1], res.converged   # the swing-up's first torque, final state, status
```
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from .plant import plant_functions, rk4_step
from .sqp import solve_least_squares_nlp

__all__ = ["TrajectoryProblem", "TrajectoryResult", "trajopt", "METHODS"]

METHODS = ("shooting", "transcription", "hermite_simpson")


class TrajectoryResult(NamedTuple):
    """`t` (N+1,) knot times, `x` (N+1, nx), `u` (N, nu) ((N+1, nu) for Hermite-Simpson),
    `cost`, `violation` (max constraint error), `iterations`, `converged`."""

    t: jax.Array
    x: jax.Array
    u: jax.Array
    cost: jax.Array
    violation: jax.Array
    iterations: jax.Array
    converged: jax.Array


def _sqrt_psd(M):
    """Symmetric square root of a positive semidefinite matrix (traceable)."""
    w, V = jnp.linalg.eigh(0.5 * (M + M.T))
    return (V * jnp.sqrt(jnp.clip(w, 0.0))) @ V.T


def _weight(name, value, size):
    M = np.asarray(value, dtype=float) if not isinstance(value, jax.Array) else value
    if M.ndim == 0:
        M = M * jnp.eye(size)
    elif M.ndim == 1:
        M = jnp.diag(jnp.asarray(M))
    if M.shape != (size, size):
        raise ParameterError(f"trajopt: {name} has shape {M.shape}; expected ({size}, {size}) or its diagonal")
    return jnp.asarray(M, jnp.float64)


def _rows(value, rows, size, name):
    v = jnp.asarray(value, jnp.float64)
    if v.size == size:
        return jnp.broadcast_to(jnp.reshape(v, (size,)), (rows, size))
    if v.size == (rows - 1) * size:  # one row short: repeat the last
        v = jnp.reshape(v, (rows - 1, size))
        return jnp.concatenate([v, v[-1:]])
    if v.size != rows * size:
        raise ParameterError(f"trajopt: {name} has shape {v.shape}; expected ({size},) or ({rows}, {size})")
    return jnp.reshape(v, (rows, size))


class TrajectoryProblem:
    """The transcription of one horizon: sizes, variables and the NLP functions.

    `dynamics(x, u)` returns x' (flat arrays). Static: `N`, `dt`, `nh`,
    `method`, `nu`, whether states are bounded. Everything passed to
    `solve` (x0, references, weights, bounds, initial guess) may be traced.
    """

    def __init__(self, dynamics: Callable, nx: int, nu: int, N: int, dt: float, method: str = "transcription",
                 nh: int = 1, state_bounds: bool = False):
        if method not in METHODS:
            raise ParameterError(f"trajopt: method={method!r} is not one of {METHODS}")
        if int(N) < 1 or int(nh) < 1:
            raise ParameterError(f"trajopt: N={N} and nh={nh} must be positive integers")
        if not float(dt) > 0:
            raise ParameterError(f"trajopt: dt={dt!r} must be positive")
        if method == "shooting" and state_bounds:
            raise ParameterError("trajopt: direct shooting cannot bound the states (lb_x/ub_x); use "
                                 "method='transcription' or 'hermite_simpson'")
        self.f = lambda x, u: jnp.reshape(dynamics(x, u), (-1,))
        self.nx, self.nu, self.N, self.dt, self.nh = int(nx), int(nu), int(N), float(dt), int(nh)
        self.method = method
        self.n_knots_u = self.N + 1 if method == "hermite_simpson" else self.N

    # -- variables --------------------------------------------------------------
    @property
    def num_variables(self) -> int:
        nu_total = self.n_knots_u * self.nu
        return nu_total if self.method == "shooting" else (self.N + 1) * self.nx + nu_total

    def split(self, z):
        nu_total = self.n_knots_u * self.nu
        U = jnp.reshape(z[-nu_total:], (self.n_knots_u, self.nu))
        if self.method == "shooting":
            return None, U
        return jnp.reshape(z[: (self.N + 1) * self.nx], (self.N + 1, self.nx)), U

    def step(self, x, u):
        """x after one interval dt with u held (nh RK4 steps)."""
        return rk4_step(lambda x, u, t: self.f(x, u), x, u, self.dt, self.nh)

    def rollout(self, x0, U):
        """States x_0..x_N under the held inputs U (first N rows)."""
        def body(x, u):
            x_next = self.step(x, u)
            return x_next, x_next

        _, X = jax.lax.scan(body, x0, U[: self.N])
        return jnp.concatenate([x0[None], X])

    def states(self, z, x0):
        X, U = self.split(z)
        return self.rollout(x0, U) if X is None else X

    # -- the NLP ----------------------------------------------------------------
    def residual(self, z, x0, x_ref, u_ref, Qh, QNh, Rh):
        X, U = self.states(z, x0), self.split(z)[1]
        ex = (X[:-1] - x_ref[:-1]) @ Qh.T
        eN = QNh @ (X[-1] - x_ref[-1])
        eu = (U - u_ref) @ Rh.T
        return jnp.concatenate([ex.reshape(-1), eN, eu.reshape(-1)])

    def defects(self, z, x0):
        X, U = self.split(z)
        if X is None:
            return jnp.zeros((0,))
        if self.method == "transcription":
            nxt = jax.vmap(self.step)(X[:-1], U)
        else:
            h = self.dt
            F = jax.vmap(self.f)(X, U)
            xm = 0.5 * (X[:-1] + X[1:]) + h / 8.0 * (F[:-1] - F[1:])
            um = 0.5 * (U[:-1] + U[1:])
            Fm = jax.vmap(self.f)(xm, um)
            nxt = X[:-1] + h / 6.0 * (F[:-1] + 4.0 * Fm + F[1:])
        return jnp.concatenate([X[0] - x0, (X[1:] - nxt).reshape(-1)])

    def bounds(self, lb_u, ub_u, lb_x, ub_x):
        lu = jnp.tile(jnp.broadcast_to(lb_u, (self.nu,)), self.n_knots_u)
        uu = jnp.tile(jnp.broadcast_to(ub_u, (self.nu,)), self.n_knots_u)
        if self.method == "shooting":
            return lu, uu
        free = jnp.full((self.nx,), jnp.inf)
        lx = jnp.concatenate([-free, jnp.tile(jnp.broadcast_to(lb_x, (self.nx,)), self.N)])
        ux = jnp.concatenate([free, jnp.tile(jnp.broadcast_to(ub_x, (self.nx,)), self.N)])
        return jnp.concatenate([lx, lu]), jnp.concatenate([ux, uu])

    def input_rows(self, value, name="u"):
        """An input array (nu,) or per interval, as (knots, nu)."""
        return _rows(value, self.n_knots_u, self.nu, name)

    def initial_guess(self, x0, U, lb_x=-jnp.inf, ub_x=jnp.inf):
        """Variables for the input guess U: its states by rollout, held at the last state inside
        [lb_x, ub_x] once the rollout leaves the bounds (clipping instead would put the whole
        infeasibility into one jump, a stationary point the SQP cannot leave)."""
        if self.method == "shooting":
            return U.reshape(-1)
        X = self.rollout(x0, U)
        inside = jnp.all((X >= lb_x) & (X <= ub_x), axis=1).at[0].set(True)
        valid = jnp.cumprod(inside.astype(jnp.int32)).astype(bool)
        X = jnp.where(valid[:, None], X, X[jnp.sum(valid) - 1])
        return jnp.concatenate([X.reshape(-1), U.reshape(-1)])

    def solve(self, x0, x_ref, u_ref, Q, QN, R, lb_u, ub_u, lb_x, ub_x, z0, *, max_iter=30, tol=1e-8):
        """Solve from the variables `z0`; returns (z, NLPSolution)."""
        x0 = jnp.reshape(jnp.asarray(x0, jnp.float64), (self.nx,))
        r = _rows(x_ref, self.N + 1, self.nx, "x_ref")
        v = _rows(u_ref, self.n_knots_u, self.nu, "u_ref")
        Qh, QNh, Rh = _sqrt_psd(Q), _sqrt_psd(QN), _sqrt_psd(R)
        lb, ub = self.bounds(lb_u, ub_u, lb_x, ub_x)
        constraint = None if self.method == "shooting" else (lambda z: self.defects(z, x0))
        sol = solve_least_squares_nlp(lambda z: self.residual(z, x0, r, v, Qh, QNh, Rh), z0, constraint, lb, ub,
                                      max_iter=max_iter, tol=tol)
        return sol.z, sol


def _dynamics(plant: Any) -> tuple[Callable, int]:
    if callable(plant) and not hasattr(plant, "create_context"):
        return plant, None
    fns = plant_functions(plant)
    return (lambda x, u: fns.f(x, u)), fns.nx


def trajopt(plant, x0, N: int, dt: float, Q, R, QN=None, x_ref=None, u_ref=None, lb_u=-np.inf, ub_u=np.inf,
            lb_x=None, ub_x=None, method: str = "transcription", nh: int = 1, u_init=None, max_iter: int = 50,
            tol: float = 1e-8) -> TrajectoryResult:
    """Optimise the inputs of `plant` over N intervals of length dt from x0.

    `plant` is a block with continuous state and one input port (the input
    reaches it as a vector of length nu), or a function `f(x, u) -> x'`.
    Q, R, QN are weights (matrices or diagonals; QN defaults to Q); x_ref
    (nx,) or (N+1, nx) and u_ref (nu,) or (N, nu) are references (zeros by
    default). `u_init` is the initial input guess ((nu,) or (N, nu); zeros
    clipped to the bounds). Returns a `TrajectoryResult`; check `converged`.
    Raises `ParameterError` for an unknown method or inconsistent sizes.
    """
    f, nx = _dynamics(plant)
    x0 = jnp.reshape(jnp.asarray(x0, jnp.float64), (-1,))
    nx = x0.size if nx is None else nx
    if x0.size != nx:
        raise ParameterError(f"trajopt: x0 has {x0.size} values, but the plant has {nx} states")
    Rm = np.asarray(R, dtype=float)
    nu = 1 if Rm.ndim == 0 else Rm.shape[0]
    Q = _weight("Q", Q, nx)
    R = _weight("R", R, nu)
    QN = Q if QN is None else _weight("QN", QN, nx)
    problem = TrajectoryProblem(f, nx, nu, N, dt, method, nh, state_bounds=lb_x is not None or ub_x is not None)
    lb_x = -np.inf if lb_x is None else lb_x
    ub_x = np.inf if ub_x is None else ub_x
    x_ref = jnp.zeros(nx) if x_ref is None else x_ref
    u_ref = jnp.zeros(nu) if u_ref is None else u_ref
    U0 = problem.input_rows(jnp.zeros(nu) if u_init is None else u_init, "u_init")
    U0 = jnp.clip(U0, jnp.asarray(lb_u, jnp.float64), jnp.asarray(ub_u, jnp.float64))

    @jax.jit
    def run(x0, x_ref, u_ref, Q, QN, R, lb_u, ub_u, lb_x, ub_x, U0):
        z0 = problem.initial_guess(x0, U0, lb_x, ub_x)
        z, sol = problem.solve(x0, x_ref, u_ref, Q, QN, R, lb_u, ub_u, lb_x, ub_x, z0, max_iter=max_iter, tol=tol)
        return problem.states(z, x0), problem.split(z)[1], sol

    args = [jnp.asarray(a, jnp.float64) for a in (x_ref, u_ref, lb_u, ub_u, lb_x, ub_x)]
    X, U, sol = run(x0, args[0], args[1], Q, QN, R, args[2], args[3], args[4], args[5], U0)
    t = jnp.arange(N + 1) * float(dt)
    return TrajectoryResult(t=t, x=X, u=U, cost=2.0 * sol.cost, violation=sol.violation, iterations=sol.iterations,
                            converged=sol.converged)
