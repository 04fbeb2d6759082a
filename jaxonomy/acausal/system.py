"""`AcausalSystem`: the block an `AcausalCompiler` generates (see `codegen.py` for the
function it wraps). This module does not import sympy, so the block class can be
registered in the library catalog without loading the symbolic stages."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from .errors import AcausalModelError

__all__ = ["AcausalSystem"]


class AcausalSystem(LeafSystem):
    """The block an `AcausalCompiler` generates: a semi-explicit DAE with a constant mass
    matrix (rows of zeros are algebraic equations), parameters named
    `f"{component.name}_{symbol}"`, one input port per enabled causal input, one output
    port per sensor output (or, with no sensors, one output with the whole state)."""

    def __init__(self, model: Any, z0: np.ndarray, name: str | None = None) -> None:
        super().__init__(name=name)
        self._model = model
        self.compiler = model.compiler
        self.z0 = np.asarray(z0, dtype=float)  # the consistent initial state at the default parameters
        # AcausalCompiler(scale=True): the state rows are z / state_scale (scaling.py); None otherwise.
        self.state_scale = getattr(model, "state_scale", None)
        if getattr(model, "initial_solver", None) is None:  # a model built without the compiler's stage 3
            if self.state_scale is not None:
                raise AcausalModelError(f"AcausalSystem '{name}': a scaled model needs its initial_solver "
                                        "(build it with AcausalCompiler.generate_model)")
            from .initial_state import InitialStateSolver

            model.initial_solver = InitialStateSolver(model, self.z0)
        for pname, value in model.params:
            self.declare_dynamic_parameter(pname, value)
        for u in model.inputs:
            self.declare_input_port(u.port_name)
        n = len(model.z_symbols)
        if n:
            mm = None if model.n_ode == n else np.array([1.0] * model.n_ode + [0.0] * (n - model.n_ode))

            def ode(time, state, *inputs, **params):
                return model.fn(time, state.continuous_state, params, inputs)[0]

            self.declare_continuous_state(default_value=jnp.asarray(z0, dtype=jnp.float64), ode=ode,
                                          mass_matrix=mm, requires_inputs=bool(model.rhs_inputs))
            if model.initial_solver.depends_on_parameters:
                # `simulate` re-solves the initial state at t0 for the parameters the context holds;
                # a state set by hand keeps its differential rows (docs/acausal.md).
                self.declare_initial_state(
                    lambda time, state, **params: state.with_continuous_state(self.solve_initial_state(params)),
                    None if model.n_ode == n else
                    lambda time, state, **params: state.with_continuous_state(
                        self._algebraic_rows_solved(state.continuous_state, params)))
        for k, oname in enumerate(model.output_names):
            def out(time, state, *inputs, _k=k, **params):
                z = state.continuous_state if n else jnp.zeros((0,))
                return model.fn(time, z, params, inputs)[1][_k]

            self.declare_output_port(out, name=oname, requires_inputs=list(model.output_inputs[k]))
        if not model.output_names:
            if not n:
                raise AcausalModelError(f"AcausalSystem '{self.name}': the model has no states and no sensors")
            if self.state_scale is None:
                self.declare_continuous_state_output(name="x")
            else:
                scale = jnp.asarray(self.state_scale)

                def physical_state(time, state, *inputs, **params):
                    return state.continuous_state * scale

                self.declare_output_port(physical_state, name="x", requires_inputs=False)

    def continuous_state_layout(self) -> list[tuple[str, str]]:
        """`(state name, "differential" | "algebraic")` for each row of the continuous state
        (with `scale=True` row k holds the state divided by `state_scale[k]`)."""
        m = self._model
        return [(s.name, "differential" if k < m.n_ode else "algebraic") for k, s in enumerate(m.z_symbols)]

    def parameter_names_for(self, comp) -> list[str]:
        """The names of `comp`'s parameters in this block's context (`f"{comp.name}_{symbol}"`)."""
        names = [p.name for p in comp.parameters.values()]
        if not any(c is comp for c in self.compiler.diagram.comps):
            raise AcausalModelError(
                f"AcausalSystem '{self.name}': {type(comp).__name__} '{comp.name}' is not part of this model")
        return names

    def consistent_initial_state(self, parameters: dict | None = None) -> np.ndarray:
        """The consistent initial state for other parameter values, solved on the host in NumPy
        (the block's default state was solved at the defaults): `parameters` maps names
        (`"r1_R"`, or `"<block>.r1_R"` as a diagram context names them) to values; the others
        keep their defaults. Raises `AcausalModelError` naming the fixed initial values when no
        consistent state exists. With `scale=True` it is the scaled state the block integrates
        (physical / `state_scale`). Inside `jax.jit`, `jax.grad` or `jax.vmap` use
        `solve_initial_state` or `with_consistent_initial_state` instead."""
        own = {name: np.asarray(value, dtype=float) for name, value in self._own_parameters(parameters).items()}
        return self._model.consistent_initial_state(own, warn=False)

    def solve_initial_state(self, parameters: dict | None = None):
        """The consistent initial state for `parameters` (names as `consistent_initial_state`
        takes them) as a JAX array: the host solve's iterations written in JAX
        (`initial_state.py`), compiled once for all values, so it is traceable, vmappable and
        differentiable (`jax.grad` sees the initial state's dependence on the parameters).
        Causal inputs are taken at their default values. NaN where the iterations do not converge."""
        z = self._model.initial_solver(self._own_parameters(parameters))
        return z if self.state_scale is None else z / jnp.asarray(self.state_scale)

    def with_consistent_initial_state(self, context, keep_differential: bool = False):
        """`context` (this block's own, or a diagram's that holds it) with this block's continuous
        state replaced by the consistent initial state at the parameter values the context holds:
        `jx.simulate(diagram, block.with_consistent_initial_state(ctx.with_parameter("rc.r1_R", 2.0)), ...)`.
        JAX throughout (see `solve_initial_state`): a new value recompiles nothing, and under
        `jax.grad` the initial state follows the parameters. With `keep_differential=True` the
        differential rows stay as the context holds them (a state set by hand) and only the
        algebraic rows are solved for them (Newton; the declared initial values are not used)."""
        leaf = context[self.system_id]
        params = dict(leaf.parameters)
        if keep_differential:
            z = self._algebraic_rows_solved(leaf.continuous_state, params)
        else:
            z = self.solve_initial_state(params)
        new = leaf.with_continuous_state(z)
        return new if leaf is context else context.with_subcontext(self.system_id, new)

    def _algebraic_rows_solved(self, z, params: dict):
        """The block's state `z` (scaled as the block integrates it) with its algebraic rows solved
        for its differential rows at the parameters `params` (JAX; NaN where Newton fails)."""
        z = jnp.asarray(z, dtype=jnp.float64)
        solver = self._model.initial_solver
        if self.state_scale is None:
            return solver.algebraic(z, self._own_parameters(params))
        d = jnp.asarray(self.state_scale)
        return solver.algebraic(z * d, self._own_parameters(params)) / d

    def initial_states_for(self, param_batches: dict):
        """The consistent initial states (shape (N, n_states)) for `simulate_batch`'s
        `param_batches` (`{"rc.r1_R": values, ...}`; other blocks' entries are ignored, an entry
        with no batch axis applies to every member): pass them as
        `initial_states={"rc": block.initial_states_for(param_batches)}`."""
        own = self._own_parameters(param_batches, others="skip")
        defaults = self._model.initial_solver.defaults
        values, axes = {}, {}
        for name, value in own.items():
            arr = jnp.asarray(value, dtype=jnp.float64)
            values[name] = arr
            axes[name] = 0 if arr.ndim == np.ndim(defaults.get(name, 0.0)) + 1 else None
        sizes = {int(values[k].shape[0]) for k, a in axes.items() if a == 0}
        if len(sizes) != 1:
            raise AcausalModelError(
                f"AcausalSystem '{self.name}': initial_states_for needs parameters of this block with one batch "
                f"size along axis 0, got sizes {sorted(sizes) or 'none'} for {sorted(param_batches)}")
        if not any(a == 0 for n, a in axes.items() if n in defaults):  # only parameters the state ignores
            return jnp.broadcast_to(self.solve_initial_state(), (sizes.pop(), len(self.z0)))
        return jax.vmap(self.solve_initial_state, in_axes=(axes,))(values)

    def _own_parameters(self, parameters: dict | None, others: str = "raise") -> dict:
        """`parameters` by this block's own names: `"r1_R"` or a path ending in `"<block>.r1_R"`.
        A path to another block raises (or, with `others="skip"`, is left out)."""
        own = {}
        for key, value in (parameters or {}).items():
            prefix, _, name = str(key).rpartition(".")
            if prefix and prefix.rpartition(".")[2] != self.name:
                if others == "skip":
                    continue
                raise AcausalModelError(
                    f"AcausalSystem '{self.name}': '{key}' is not a parameter of this block; name its parameters "
                    f"as 'r1_R' or '{self.name}.r1_R'")
            if name not in self._dynamic_parameters:
                raise AcausalModelError(
                    f"AcausalSystem '{self.name}': no parameter '{name}'; the parameters are "
                    f"{sorted(self._dynamic_parameters)}")
            own[name] = value
        return own

    def state_index(self, symbol_name: str) -> int:
        """Row of the state named `symbol_name` (e.g. "c1_V")."""
        names = self._model.z_names
        if symbol_name not in names:
            raise KeyError(f"AcausalSystem '{self.name}': no state named '{symbol_name}'; the states are {names}")
        return names.index(symbol_name)
