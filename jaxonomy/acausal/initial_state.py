"""The consistent initial state of a compiled acausal model as a JAX function of its parameters.

The block's default state is solved once, on the host, at the default parameter values
(`codegen._Model.consistent_initial_state`: Gauss-Newton on the algebraic rows and the
fixed initial values as hard equations, the weak initial values as soft ones, then a
projection onto the hard equations). Where that state depends on parameters (the
algebraic rows of a circuit whose unknowns stay implicit, a fixed initial value on a
quantity that is not a state, a weak initial value the equations override), a new
parameter value needs a new initial state. `InitialStateSolver` is the same two-stage
solve written in JAX: a fixed number of iterations (`lax.scan`), warm-started from the
host solution at the defaults, with exact Jacobians (`jax.jacfwd`) and minimum-norm
steps (`jnp.linalg.pinv`). Being plain JAX it is traceable (one compile serves every
value), vmappable (`simulate_batch` sweeps) and differentiable: `jax.grad` sees the
initial state's dependence on the parameters (differentiating through the converged
iterations gives the implicit-function derivative).

When the model's initial state cannot depend on parameters (no algebraic rows and
initial values only on differential states) the solver returns those values as constants.
If the iterations do not converge (the largest residual of the hard equations above
1e-8), the state is NaN, which a simulation reports as a non-finite state; the host
`block.consistent_initial_state(params)` then names the fixed values that conflict.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["InitialStateSolver"]

GAUSS_NEWTON_ITERATIONS = 20
PROJECTION_ITERATIONS = 10
_HARD_WEIGHT = 1e4  # as the host solve: the hard rows weigh 1e4 in the Gauss-Newton stage


class InitialStateSolver:
    """`solver(params)`: the physical consistent initial state (a JAX array) of the generated
    `_Model` `model` for the parameter dict `params` (the model's parameter names; missing
    ones take their defaults, extra ones are ignored), inputs at their default values.
    `z_start` is the host solution at the default parameters (the warm start)."""

    def __init__(self, model: Any, z_start: np.ndarray) -> None:
        n = len(model.z_symbols)
        self.n, self.n_ode = n, model.n_ode
        index = {s: k for k, s in enumerate(model.z_symbols)}
        guess = np.zeros(n)
        for s, ic, _fixed, _var in model.ic_items:
            if s in index:
                guess[index[s]] = ic
        self.guess = guess
        self.constant = n == 0 or (n == model.n_ode and all(
            s in index and index[s] < model.n_ode for s, *_ in model.ic_items))
        self.z_start = np.asarray(z_start, dtype=float)
        fixed = np.array([f for _s, _ic, f, _v in model.ic_items], dtype=bool)
        self.fixed, self.weak = np.flatnonzero(fixed), np.flatnonzero(~fixed)
        self.targets = np.array([ic for _s, ic, _f, _v in model.ic_items], dtype=float)
        self.defaults = {name: np.asarray(value, dtype=float) for name, value in model.params}
        self.inputs = tuple(u.default for u in model.inputs)
        self.fn = model.fn
        self._jitted = jax.jit(self._solve)
        self._jitted_algebraic = jax.jit(self._solve_algebraic)
        self._constant_state = None

    @property
    def depends_on_parameters(self) -> bool:
        """False when the initial state is the declared initial values whatever the parameters."""
        return not self.constant

    def parameters(self, values: dict | None) -> dict:
        """The full parameter dict: `values` (this model's names only) over the defaults, as float64
        (host values stay NumPy: the jitted call takes them without a transfer each)."""
        p = dict(self.defaults)
        for name, value in (values or {}).items():
            if name in p:
                p[name] = (jnp.asarray(value, dtype=jnp.float64) if isinstance(value, jax.Array)
                           else np.asarray(value, dtype=np.float64))
        return p

    def __call__(self, values: dict | None = None) -> jax.Array:
        if self.constant:
            if self._constant_state is None:
                self._constant_state = jnp.asarray(self.guess, dtype=jnp.float64)
            return self._constant_state
        return self._jitted(self.parameters(values))

    def algebraic(self, z, values: dict | None = None) -> jax.Array:
        """The physical state `z` with its algebraic rows solved for its differential rows as
        they are (Newton from `z`'s algebraic values; initial values ignored): for a state set by
        hand. NaN where the iterations do not converge."""
        z = jnp.asarray(z, dtype=jnp.float64)
        if self.n == self.n_ode:
            return z
        return self._jitted_algebraic(z, self.parameters(values))

    def _solve_algebraic(self, z, p: dict) -> jax.Array:
        fn, n_ode = self.fn, self.n_ode
        u = tuple(jnp.asarray(v, dtype=jnp.float64) for v in self.inputs)
        x = z[:n_ode]

        def g(y):
            return fn(0.0, jnp.concatenate([x, y]), p, u)[0][n_ode:]

        def step(y, _):
            return y - jnp.linalg.pinv(jax.jacfwd(g)(y)) @ g(y), None

        y, _ = jax.lax.scan(step, z[n_ode:], None, length=GAUSS_NEWTON_ITERATIONS)
        y = jnp.where(jnp.max(jnp.abs(g(y))) <= 1e-8, y, jnp.nan)
        return jnp.concatenate([x, y])

    def compiled_count(self) -> int:
        """How many times the solver has been compiled (one per parameter shape and dtype)."""
        return int(self._jitted._cache_size())

    def _solve(self, p: dict) -> jax.Array:
        fn, n_ode, fixed, weak = self.fn, self.n_ode, self.fixed, self.weak
        targets = jnp.asarray(self.targets)
        u = tuple(jnp.asarray(v, dtype=jnp.float64) for v in self.inputs)

        def parts(z):
            rhs, _outs, ics = fn(0.0, z, p, u)
            return rhs[n_ode:], jnp.reshape(ics, (-1,)) - targets

        def stacked(z):
            g, dev = parts(z)
            return jnp.concatenate([_HARD_WEIGHT * g, _HARD_WEIGHT * dev[fixed], dev[weak]])

        def hard(z):
            g, dev = parts(z)
            return jnp.concatenate([g, dev[fixed]])

        def newton(residual):
            def step(z, _):
                return z - jnp.linalg.pinv(jax.jacfwd(residual)(z)) @ residual(z), None
            return step

        z = jnp.asarray(self.z_start, dtype=jnp.float64)
        z, _ = jax.lax.scan(newton(stacked), z, None, length=GAUSS_NEWTON_ITERATIONS)
        n_hard = (self.n - n_ode) + fixed.size
        if n_hard:
            z, _ = jax.lax.scan(newton(hard), z, None, length=PROJECTION_ITERATIONS)
            converged = jnp.max(jnp.abs(hard(z))) <= 1e-8
            z = jnp.where(converged, z, jnp.nan)
        return z
