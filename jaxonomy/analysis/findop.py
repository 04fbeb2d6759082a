"""`findop`: operating points (equilibria, trims) by root finding on exact Jacobians.

Unknowns are the states (all but `fixed_states`) and the values of the
`free_inputs`; equations are x' = 0 (continuous) or x[k+1] = x[k] (discrete), plus
y = `y_target` for the chosen `outputs`. The nonlinear least-squares problem
is solved with `scipy.optimize.least_squares`, with the Jacobian from
`jax.jacfwd` (compiled once per structure).
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from ..framework.errors import ParameterError, SimulationError
from .linearize import OperatingPoint
from .open_loop import PortSpec, open_loop

__all__ = ["findop"]


def findop(
    system,
    context=None,
    *,
    inputs: PortSpec | Sequence[PortSpec] | None = None,
    u0: Any = None,
    free_inputs: bool | Sequence[int] = (),
    outputs: PortSpec | Sequence[PortSpec] | None = None,
    y_target: Any = None,
    x0: Any = None,
    fixed_states: Sequence[int] = (),
    tol: float = 1e-10,
    max_iter: int = 200,
) -> OperatingPoint:
    """An operating point of `system` near the state of `context` (or `x0`).

    - `inputs`, `u0`: input ports opened as in `linearize` (default: the root's
      own inputs) and their values (default: what their sources give; an
      unconnected input needs one).
    - `free_inputs`: which of `inputs` (indices into that list, or True for all)
      are unknowns too, `u0` being their initial guess; the others keep `u0`.
    - `outputs` and `y_target`: output ports constrained to the stacked target values.
    - `x0`: initial guess of the flat state (default: the context's state).
    - `fixed_states`: indices into the flat state that keep their initial value.
    - `tol`: the point is accepted when the largest residual is below tol
      (scaled by 1 + the largest magnitude in the solution).

    Returns an `OperatingPoint` whose `context` holds the state found and whose
    `input_values` are the inputs found (pass the point as `u0=` to `linearize`).
    Raises `SimulationError` when the solver does not reach `tol`.

    ```python
    op = findop(pendulum, ctx, x0=[3.0, 0.0], u0=0.0)   # the upright equilibrium, near x0
    lin = linearize(pendulum, op.context, u0=op)
    trim = findop(plane, ctx, u0=[0.1], free_inputs=True, outputs=["plane.0"], y_target=[100.0])
    ```
    """
    model = open_loop(system, context, inputs, [] if outputs is None else outputs, u0=u0)
    n, m = int(model.x0.size), int(model.u0.size)
    x_init = np.asarray(model.x0 if x0 is None else x0, dtype=float).reshape(-1)
    if x_init.size != n:
        raise ParameterError(f"findop: x0 has {x_init.size} values, but the system has {n} states "
                             f"({list(model.state_names)})")
    fixed = np.zeros(n, dtype=bool)
    fixed[np.asarray(list(fixed_states), dtype=int)] = True
    free = np.flatnonzero(~fixed)
    # Positions of the free inputs in the flat u vector.
    sizes = [int(np.size(v)) for v in model.input_values(model.u0)]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    chosen = range(len(sizes)) if free_inputs is True else ([] if free_inputs is False else list(free_inputs))
    for j in chosen:
        if not 0 <= j < len(sizes):
            raise ParameterError(f"findop: free_inputs index {j} is out of range for {len(sizes)} input(s) "
                                 f"{model.input_labels}")
    free_u = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in chosen] or [np.zeros(0)]).astype(int)
    u_fixed = jnp.asarray(model.u0)
    p = 0
    target = None
    if outputs is not None:
        p = int(model.y_packing.size)
        if y_target is None:
            raise ParameterError("findop: outputs were given without y_target (the values they must take)")
        target = jnp.asarray(np.asarray(y_target, dtype=float).reshape(-1))
        if target.size != p:
            raise ParameterError(f"findop: y_target has {target.size} values, but the outputs "
                                 f"{list(model.output_names)} have {p}")
    discrete = model.kind == "discrete"
    x_fixed = jnp.asarray(x_init)

    def unpack(z):
        x = x_fixed.at[jnp.asarray(free)].set(z[: free.size]) if free.size else x_fixed
        u = u_fixed.at[jnp.asarray(free_u)].set(z[free.size:]) if free_u.size else u_fixed
        return x, u

    def residual(z):
        x, u = unpack(z)
        fx = model.f(x, u)
        r = fx - x if discrete else fx
        if target is not None:
            r = jnp.concatenate([r, model.h(x, u) - target])
        return r

    res_fn = jax.jit(residual)
    jac_fn = jax.jit(jax.jacfwd(residual))
    z0 = np.concatenate([x_init[free], np.asarray(model.u0)[free_u]])
    if z0.size == 0:
        raise ParameterError("findop: nothing to solve for (every state is fixed and no input is free)")
    n_eq = n + p
    method = "lm" if n_eq >= z0.size else "trf"
    sol = scipy.optimize.least_squares(lambda z: np.asarray(res_fn(jnp.asarray(z))),
                                       z0, jac=lambda z: np.asarray(jac_fn(jnp.asarray(z))), method=method,
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=max_iter * max(1, z0.size))
    worst = float(np.max(np.abs(sol.fun))) if sol.fun.size else 0.0
    scale = 1.0 + float(np.max(np.abs(sol.x)))
    if not np.isfinite(worst) or worst > tol * scale:
        raise SimulationError(
            f"findop did not converge: the largest residual is {worst:.3g} (tolerance {tol * scale:.3g}) after "
            f"{sol.nfev} evaluations ({sol.message}). Try another x0 or u0, fewer output targets, or fix some states"
        )
    x, u = (np.asarray(v) for v in unpack(jnp.asarray(sol.x)))
    fx, y = (np.asarray(v) for v in jax.jit(model.fh)(jnp.asarray(x), jnp.asarray(u)))
    values = tuple(np.asarray(v) for v in model.input_values(u))
    return OperatingPoint(time=float(model.t), x=x, u=u, y=y, residual=fx - x if discrete else fx,
                          input_values=values, context=model.context_with(x))
