"""A submodel (a block or a diagram) run from inside another block.

Container blocks (`EnabledSubsystem`, `TriggeredSubsystem`, `ForEach`, ...)
wrap a submodel: they build its `EvaluationPlan` once and call the plan's pure
functions from their own callbacks. The submodel's leaf states become the
container's state:

- the continuous states of all its leaves, flattened into one vector (the
  container's continuous state);
- everything else (discrete states, modes, caches) as a tuple of `LeafState`s
  without their continuous part (kept in the container's discrete state).

The submodel's periodic events are driven by one periodic update of the
container at the greatest common divisor of their periods and offsets, with a
tick counter deciding which are due, so that every update due at one time
reads the pre-update state (the framework's semantics for a whole diagram).
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..framework.context import DiagramContext, LeafContext
from ..framework.errors import BuildError, ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc
from ..framework.plan import context_arrays, get_plan, resolve_deferred_defaults
from ..framework.system_base import SystemBase

__all__ = ["Submodel", "FunctionBlock", "SUBMODEL_DOC", "N_INPUTS_DOC", "example_double"]


class FunctionBlock(LeafSystem):
    """A plain Python function seen as a block: `n_inputs` inputs, one output.

    Without `state_dynamics` the output is `fn(*inputs)`. With it, the block
    has a continuous state `x` (starting at `initial_state`), `x' =
    state_dynamics(x, *inputs)` and the output is `fn(x, *inputs)`.
    """

    def __init__(self, fn: Callable, n_inputs: int, state_dynamics: Callable | None = None,
                 initial_state: Any = None, name: str = "function"):
        super().__init__(name=name)
        for _ in range(int(n_inputs)):
            self.declare_input_port()
        if state_dynamics is None:
            self.declare_output_port(lambda time, state, *u, **p: fn(*u), requires_inputs=True)
            return
        if initial_state is None:
            raise ParameterError(f"'{name}': state_dynamics needs initial_state (the state at t0)")
        self.declare_continuous_state(
            default_value=initial_state,
            ode=lambda time, state, *u, **p: state_dynamics(state.continuous_state, *u),
        )
        self.declare_output_port(lambda time, state, *u, **p: fn(state.continuous_state, *u), requires_inputs=True)


def _strip(state):
    return dataclasses.replace(state, continuous_state=None)


def _fraction(x: float) -> Fraction:
    f = Fraction(x).limit_denominator(10**9)
    if abs(float(f) - x) > 1e-12 * max(1.0, abs(x)):
        f = Fraction(round(x * 10**9), 10**9)
    return f


def _gcd(values: Sequence[Fraction]) -> Fraction:
    den = 1
    for v in values:
        den = den * v.denominator // math.gcd(den, v.denominator)
    num = 0
    for v in values:
        num = math.gcd(num, int(v * den))
    return Fraction(num, den)


def _has_deferred_defaults(system: SystemBase) -> bool:
    """Whether some state of `system` takes its shape from an input (resolved with a context)."""
    return any(callable(leaf._discrete_default)
               or any(c.default is None or callable(c.default) for c in leaf._caches)
               for leaf in system.leaves())


def _unresolved_context(system: SystemBase):
    t = jnp.asarray(0.0, jnp.float64)
    if isinstance(system, LeafSystem):
        return LeafContext(system, t, system.default_state(), system.default_parameters())
    subs = {leaf.system_id: LeafContext(leaf, t, leaf.default_state(), leaf.default_parameters())
            for leaf in system.leaves()}
    ctx = DiagramContext(system, t, subs)
    overrides = getattr(system, "_parameter_overrides", None)
    return ctx.with_parameters(overrides) if overrides else ctx


def _context_with_scalar_inputs(system: SystemBase, label: str):
    """A context of `system`; states sized from unknown inputs are sized for scalar inputs."""
    try:
        ext = [jax.ShapeDtypeStruct((), jnp.float64) if p.fixed_value is None else p.fixed_value
               for p in system.input_ports]
        return resolve_deferred_defaults(system, _unresolved_context(system), external_inputs=ext)
    except Exception as exc:  # reported with the container's name
        raise BuildError(f"{label}: cannot create a context of the submodel '{system.name}': {exc}") from exc


class Submodel:
    """The plan of a submodel and the pure functions a container calls.

    Every function takes the container-side pieces: `xc` (the flat continuous
    state, or None), `rest` (tuple of leaf states without continuous state),
    `p` (the container's parameter dict, holding the submodel's parameters
    under `"leaf/param"` names) and `ext` (values of the submodel's inputs).
    """

    def __init__(self, label: str, submodel: Any, n_inputs: int | None, state_dynamics: Callable | None = None,
                 initial_state: Any = None):
        self.label = label
        if isinstance(submodel, SystemBase):
            if state_dynamics is not None or initial_state is not None:
                raise ParameterError(
                    f"{label}: state_dynamics and initial_state are for a callable submodel; the submodel "
                    f"'{submodel.name}' is a system and declares its own states"
                )
            system = submodel
            n = len(system.input_ports)
            if n_inputs is not None and int(n_inputs) != n:
                raise ParameterError(
                    f"{label}: n_inputs={n_inputs} but the submodel '{system.name}' has {n} input port(s); "
                    f"set n_inputs={n}"
                )
        elif callable(submodel):
            if n_inputs is None or int(n_inputs) < 0:
                raise ParameterError(f"{label}: n_inputs={n_inputs!r}; give the number of arguments of the function")
            system = FunctionBlock(submodel, int(n_inputs), state_dynamics, initial_state)
        else:
            raise ParameterError(
                f"{label}: submodel={submodel!r} is neither a block, a diagram nor a function; pass a LeafSystem, "
                "a Diagram with exported ports, or a Python function of the inputs"
            )
        self.system = system
        get_plan(system)  # checks the submodel's wiring and algebraic loops
        self.deferred = _has_deferred_defaults(system)
        ctx = _context_with_scalar_inputs(system, label)
        plan = get_plan(system)
        self.plan = plan
        _, states, params = context_arrays(plan, ctx)
        for i, leaf in enumerate(plan.leaves):
            if leaf.has_mass_matrix:
                raise BuildError(f"{label}: block '{plan.paths[i]}' of the submodel has a mass matrix (a DAE); "
                                 "containers support ODE submodels only")
        self.n_inputs = len(system.input_ports)
        self.n_outputs = len(plan.root_outputs)
        self.output_names = [port.name for port in system.output_ports]
        self.cont_index = [i for i, s in enumerate(states) if s.continuous_state is not None]
        cont = tuple(states[i].continuous_state for i in self.cont_index)
        flat, self._unravel = ravel_pytree(cont)
        self.x0 = jnp.asarray(flat, jnp.float64) if self.cont_index else None
        self.rest0 = tuple(_strip(s) for s in states)
        self.param_keys: list[list[tuple[str, str]]] = []
        self.param_defaults: dict[str, Any] = {}
        for i, leaf_params in enumerate(params):
            prefix = plan.paths[i].replace(".", "/")
            keys = []
            for name, value in leaf_params.items():
                flat_name = f"{prefix}/{name}"
                keys.append((name, flat_name))
                self.param_defaults[flat_name] = value
            self.param_keys.append(keys)
        self.output_feedthrough = [self._external_dependencies(i, p) for i, p in plan.root_outputs]
        self._schedule()
        self.zero_crossings = [z for z in plan.zero_crossings if z.event.direction != "none"]
        self._zc_index = [plan.zero_crossings.index(z) for z in self.zero_crossings]

    # -- structure ----------------------------------------------------------------
    def _external_dependencies(self, leaf: int, port: int) -> list[int]:
        plan = self.plan
        found, seen, stack = set(), set(), [(leaf, port)]
        while stack:
            node = stack.pop()
            if node in seen:
                continue
            seen.add(node)
            for k in plan.feedthrough(*node):
                src = plan.sources[node[0]][k]
                if src.kind == "external":
                    found.add(src.port)
                elif src.kind == "output":
                    stack.append((src.leaf, src.port))
        return sorted(found)

    def _schedule(self) -> None:
        entries = [(e.update.period, e.update.offset) for e in self.plan.periodic]
        self.has_periodic = bool(entries)
        if not entries:
            self.base_period, self.entry_period, self.entry_offset = None, (), ()
            return
        fracs = [_fraction(p) for p, _ in entries if math.isfinite(p)]
        fracs += [_fraction(o) for _, o in entries if o > 0]
        if not fracs:  # only one-shot events at t0
            self.base_period = math.inf
            self.entry_period = tuple(0 for _ in entries)
            self.entry_offset = tuple(0 for _ in entries)
            return
        base = _gcd(fracs)
        self.base_period = float(base)
        self.entry_period = tuple(round(_fraction(p) / base) if math.isfinite(p) else 0 for p, _ in entries)
        self.entry_offset = tuple(round(_fraction(o) / base) for _, o in entries)

    def due(self, tick) -> jax.Array:
        """Which periodic entries of the submodel are due at container tick `tick`."""
        out = []
        for per, off in zip(self.entry_period, self.entry_offset):
            if per == 0:
                out.append(tick == off)
            else:
                out.append((tick >= off) & (jnp.mod(tick - off, per) == 0))
        return jnp.stack(out) if out else jnp.zeros((0,), bool)

    # -- values -------------------------------------------------------------------
    def states(self, xc, rest) -> tuple:
        if not self.cont_index:
            return tuple(rest)
        cont = self._unravel(xc)
        states = list(rest)
        for j, i in enumerate(self.cont_index):
            states[i] = dataclasses.replace(rest[i], continuous_state=cont[j])
        return tuple(states)

    def split(self, states) -> tuple:
        rest = tuple(_strip(s) for s in states)
        if not self.cont_index:
            return None, rest
        flat, _ = ravel_pytree(tuple(states[i].continuous_state for i in self.cont_index))
        return flat.astype(jnp.float64), rest

    def params(self, p: dict) -> tuple:
        return tuple({name: p[flat] for name, flat in keys} for keys in self.param_keys)

    def outputs(self, t, xc, rest, p, ext, which: Sequence[int] | None = None) -> list:
        ports = self.plan.root_outputs if which is None else [self.plan.root_outputs[j] for j in which]
        return self.plan.outputs(t, self.states(xc, rest), self.params(p), tuple(ext), ports)

    def derivative(self, t, xc, rest, p, ext):
        derivs = self.plan.derivatives(t, self.states(xc, rest), self.params(p), tuple(ext))
        flat, _ = ravel_pytree(tuple(derivs[i] for i in self.cont_index))
        return flat.astype(jnp.float64)

    def update(self, t, xc, rest, p, ext, due) -> tuple:
        """`rest` after the periodic entries flagged in `due`."""
        states = self.plan.discrete_update(t, self.states(xc, rest), self.params(p), tuple(ext), due)
        return tuple(_strip(s) for s in states)

    def update_all(self, t, xc, rest, p, ext) -> tuple:
        return self.update(t, xc, rest, p, ext, jnp.ones((len(self.plan.periodic),), bool))

    def guard(self, k: int, t, xc, rest, p, ext):
        """Value of the submodel's k-th (non-"none") zero-crossing guard."""
        z = self.zero_crossings[k]
        plan = self.plan
        ev = plan.evaluator(t, self.states(xc, rest), self.params(p), tuple(ext))
        g = z.event.guard(t, ev.states[z.leaf], *ev.inputs(z.leaf), **ev.params[z.leaf])
        return jnp.reshape(jnp.asarray(g), ()).astype(jnp.float64)

    def reset(self, k: int, t, xc, rest, p, ext, gate=True) -> tuple:
        """(xc, rest) after the k-th zero crossing's reset (and mode change), where `gate` holds."""
        states = self.states(xc, rest)
        active = self.plan.guards_active(states)
        n = len(self.plan.zero_crossings)
        j = self._zc_index[k]
        triggered = (jnp.arange(n) == j) & active & gate
        states = self.plan.apply_resets(t, states, self.params(p), tuple(ext), triggered)
        return self.split(states)

    def default_states(self) -> tuple:
        return self.x0, self.rest0

    def initial_rest(self, ext: Sequence) -> tuple:
        """The submodel's initial `rest` for inputs shaped like `ext` (values or ShapeDtypeStructs).

        Differs from `rest0` only for states sized from the submodel's inputs."""
        if not self.deferred:
            return self.rest0
        ctx = resolve_deferred_defaults(self.system, _unresolved_context(self.system), external_inputs=list(ext))
        _, states, _ = context_arrays(self.plan, ctx)
        return tuple(_strip(s) for s in states)


def broadcast_like(value: Any, like: Any) -> Any:
    """`value` broadcast to the shape and dtype of each leaf of `like`."""
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(value, dtype=jnp.result_type(a)),
                                                             jnp.shape(a)), like)


def per_output(value: Any, n: int, label: str, name: str) -> list:
    """A scalar-or-sequence parameter as one entry per output."""
    if isinstance(value, (list, tuple)) and len(value) == n and n != 1:
        return list(value)
    if isinstance(value, (list, tuple)) and n == 1 and len(value) == 1:
        return [value[0]]
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ParameterError(f"{label}: {name}={value!r} is not numeric")
    return [value] * n


# Shared metadata of the container blocks.
SUBMODEL_DOC = ParamDoc(
    "The submodel: a LeafSystem, a Diagram with exported inputs and outputs, or a Python function of the "
    "inputs returning one output.", type="system"
)
N_INPUTS_DOC = ("Number of data inputs. For a function it is the number of its arguments; for a system it "
                 "must equal its number of input ports.")


def example_double(u):
    """The example submodel of the container blocks' metadata."""
    return 2.0 * u
