"""Pure functions of a plant block: x' = f(x, u, t) and y = h(x, u, t).

Estimators and optimal controllers need a model as plain functions of a flat
state vector. `plant_functions` builds them from any system with continuous
state and (at most) one input port, through its evaluation plan, so
`jax.jacfwd` gives exact Jacobians and `jax.jit` compiles them.

```python
import jax
import jax.numpy as jnp
from jaxonomy.library import LTISystem
from jaxonomy.optimization import plant_functions

fns = plant_functions(LTISystem([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]))
fns.f(fns.x0, jnp.ones(1))                    # x' at the default state: [0, 1]
jax.jacfwd(fns.f, argnums=1)(fns.x0, jnp.ones(1))  # B = df/du
```
The input reaches the plant as a vector of length `nu`; the plant's
discrete states and parameters are held at their defaults.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..framework.errors import BuildError
from ..framework.plan import context_arrays, get_plan

__all__ = ["PlantFunctions", "plant_functions", "linearize_plant", "rk4_step"]


class PlantFunctions(NamedTuple):
    """`f(x, u, t=0.0) -> x'` and `h(x, u, t=0.0) -> y` over the flat state; `x0` its default value."""

    f: Callable
    h: Callable
    x0: jax.Array
    nx: int


def plant_functions(plant: Any, output_port: int = 0) -> PlantFunctions:
    """Pure `f` and `h` of `plant` (a `LeafSystem` or `Diagram` with continuous state).

    `h` is the value of the plant's output port `output_port`, raveled to a
    vector. Raises `BuildError` when the plant has no continuous state or more
    than one input port.
    """
    name = f"{type(plant).__name__} '{getattr(plant, 'name', plant)}'"
    if not hasattr(plant, "create_context"):
        raise BuildError(f"{name} is not a system; pass a LeafSystem or Diagram")
    plan = get_plan(plant)
    if plan.num_external_inputs > 1:
        raise BuildError(f"{name} has {plan.num_external_inputs} input ports; a plant model needs one (u) or none")
    ctx = plant.create_context()
    t0, states, params = context_arrays(plan, ctx)
    cont_index = [i for i, s in enumerate(states) if s.continuous_state is not None]
    if not cont_index:
        raise BuildError(f"{name} has no continuous state to estimate or control")
    flat0, unravel = ravel_pytree(tuple(states[i].continuous_state for i in cont_index))
    n_out = len(plant.output_ports)
    if n_out and not 0 <= output_port < n_out:
        raise BuildError(f"{name} has {n_out} output ports; output_port={output_port} is out of range")

    def with_x(x):
        parts = unravel(jnp.asarray(x, jnp.float64))
        new = list(states)
        for j, i in enumerate(cont_index):
            new[i] = new[i].with_continuous_state(parts[j])
        return tuple(new)

    def ext(u):
        return (jnp.asarray(u, jnp.float64),) if plan.num_external_inputs else ()

    def f(x, u, t=0.0):
        derivs = plan.derivatives(jnp.asarray(t, jnp.float64), with_x(x), params, ext(u))
        flat, _ = ravel_pytree(tuple(derivs[i] for i in cont_index))
        return flat

    def h(x, u, t=0.0):
        if not n_out:
            raise BuildError(f"{name} has no output port to use as the measurement")
        loc = plan.root_outputs[output_port]
        y = plan.outputs(jnp.asarray(t, jnp.float64), with_x(x), params, ext(u), [loc])[0]
        return jnp.reshape(jnp.asarray(y, jnp.float64), (-1,))

    return PlantFunctions(f=f, h=h, x0=flat0, nx=int(flat0.size))


def linearize_plant(plant: Any, x_eq, u_eq, output_port: int = 0) -> tuple[np.ndarray, ...]:
    """(A, B, C, D, f0, y0) of `plant` at (x_eq, u_eq) by `jax.jacfwd`; f0 = f(x_eq, u_eq), y0 = h(x_eq, u_eq)."""
    fns = plant_functions(plant, output_port)
    x = jnp.asarray(x_eq if x_eq is not None else fns.x0, jnp.float64).reshape(-1)
    u = jnp.atleast_1d(jnp.asarray(0.0 if u_eq is None else u_eq, jnp.float64)).reshape(-1)
    A, B = jax.jacfwd(fns.f, argnums=(0, 1))(x, u)
    C, D = jax.jacfwd(fns.h, argnums=(0, 1))(x, u)
    return tuple(np.asarray(M) for M in (A, B, C, D, fns.f(x, u), fns.h(x, u)))


def rk4_step(f: Callable, x, u, dt, substeps: int = 1, t=0.0):
    """`x(t + dt)` of x' = f(x, u, t) with u held, by `substeps` classical RK4 steps."""
    h = dt / substeps

    def step(x, k):
        tk = t + k * h
        k1 = f(x, u, tk)
        k2 = f(x + 0.5 * h * k1, u, tk + 0.5 * h)
        k3 = f(x + 0.5 * h * k2, u, tk + 0.5 * h)
        k4 = f(x + h * k3, u, tk + h)
        return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), None

    if substeps == 1:
        return step(x, 0)[0]
    return jax.lax.scan(step, x, jnp.arange(substeps))[0]
