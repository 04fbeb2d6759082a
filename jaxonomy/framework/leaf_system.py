"""`LeafSystem`: the base class of every block.

A block declares what it has (parameters, ports, states, events) in its
constructor. Callbacks follow one convention, `cb(time, state, *inputs,
**params)`: `state` is the block's `LeafState`, `inputs` the values of its
input ports, `params` its dynamic parameters.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .context import LeafContext, same_tree_value, time_array
from .errors import BuildError, JaxonomyError, ParameterError, StaticParameterError
from .parameter_dtypes import promoted_value
from .parameters import Parameter, parameter_values, resolve
from .ports import DependencyTicket, InputPort, OutputPort
from .state import LeafState
from .system_base import SystemBase

__all__ = ["LeafSystem", "ZeroCrossingEvent", "PeriodicUpdate", "ContinuousStateSpec", "DIRECTIONS"]

DIRECTIONS = ("crosses_zero", "positive_then_non_positive", "negative_then_non_negative", "edge_detection", "none")


@dataclasses.dataclass
class ContinuousStateSpec:
    default: Any
    ode: Callable | None
    mass_matrix: np.ndarray | None
    feedthrough: bool


@dataclasses.dataclass
class PeriodicUpdate:
    """A periodic event. `target` is "discrete" (returns x_d+) or a cache index."""

    callback: Callable | None
    period: float
    offset: float
    target: Any = "discrete"
    absolute: bool = False
    feedthrough: tuple | None = None  # inputs a sampled output reads at its tick (None: all)


@dataclasses.dataclass
class ZeroCrossingEvent:
    """A guard `g(t, state, *u, **p)` whose sign change (by `direction`) fires `reset_map`."""

    guard: Callable
    reset_map: Callable | None = None
    direction: str = "crosses_zero"
    start_mode: int | None = None
    end_mode: int | None = None
    terminal: bool = False
    name: str | None = None
    # Only located where this block's output reaches an ODE through direct feedthrough (decided when the
    # root's plan is built): a kink such as |u| matters to the solver there, and nowhere else.
    only_if_feeds_ode: bool = False
    # Evaluated once per accepted step, at its end, never inside it (`declare_zero_crossing`).
    at_step_end: bool = False


@dataclasses.dataclass
class CacheSpec:
    default: Any
    callback: Callable | None


def _array_default(name: str, block: "LeafSystem", value: Any, shape=None, dtype=None, as_array=True,
                   keep_integers: bool = False) -> Any:
    """A declared default as arrays. States and caches hold floats unless `dtype` says otherwise;
    a parameter (`keep_integers`) keeps an integer value integer and a Python number weakly
    typed (`parameter_dtypes`)."""
    value = resolve(value)
    if value is None:
        if shape is None:
            return None
        return jnp.zeros(shape, dtype=dtype or jnp.float64)
    if not as_array:
        return value
    if isinstance(value, (tuple, list)) and value and not _is_numeric_sequence(value):
        return jax.tree_util.tree_map(jnp.asarray, value)
    if hasattr(value, "_fields") or isinstance(value, dict):
        return jax.tree_util.tree_map(jnp.asarray, value)
    try:
        arr = jnp.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{type(block).__name__} '{block.name}': {name}={value!r} is not numeric: {exc}") from None
    if arr.dtype == jnp.int64 and dtype is None and name != "mode" and not keep_integers:
        arr = arr.astype(jnp.float64) if not isinstance(value, (bool, np.bool_)) else arr
    return arr


def _is_numeric_sequence(value: Any) -> bool:
    try:
        np.asarray(value, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


class LeafSystem(SystemBase):
    """Base class of blocks. Subclasses call `super().__init__(**kwargs)` first."""

    characteristic_time = 1.0

    def __new__(cls, *args: Any, **kwargs: Any) -> "LeafSystem":
        # The constructor call, recorded for `initialize` (which rebuilds a block from it).
        self = super().__new__(cls)
        self.__dict__["_init_arguments"] = (cls, args, kwargs)
        return self

    def __init__(self, name: str | None = None, ui_id: str | None = None):
        super().__init__(name=name, ui_id=ui_id)
        self._dynamic_parameters: dict[str, Any] = {}
        self._parameter_sources: dict[str, tuple] = {}  # name -> (Parameter, dtype, as_array, first value)
        self._static_parameters: dict[str, Any] = {}
        self._continuous: ContinuousStateSpec | None = None
        self._discrete_default: Any = None
        self._default_mode: int | None = None
        self._periodic: list[PeriodicUpdate] = []
        self._zero_crossings: list[ZeroCrossingEvent] = []
        self._caches: list[CacheSpec] = []
        self._project: Callable | None = None
        self._initial_state_fn: tuple[Callable, Callable | None] | None = None

    # -- parameters -------------------------------------------------------------
    def declare_dynamic_parameter(self, name: str, default_value: Any = None, shape=None, dtype=None, as_array=True):
        if name in self._static_parameters:
            raise StaticParameterError(
                f"{type(self).__name__} '{self.name}': parameter '{name}' is already static; it cannot also be dynamic"
            )
        value = _array_default(name, self, default_value, shape, dtype, as_array, keep_integers=True)
        if value is None:
            raise ParameterError(f"{type(self).__name__} '{self.name}': dynamic parameter '{name}' needs a value")
        self._dynamic_parameters[name] = value
        # A value given as a `Parameter` (or an expression of them) is read again by each `create_context`,
        # so `Parameter.set(v)` then a new context sees v (as Jaxonomy 3.1).
        if isinstance(default_value, Parameter):
            self._parameter_sources[name] = (default_value, dtype, as_array, value)
        else:
            self._parameter_sources.pop(name, None)
        self._structure_changed()

    def declare_static_parameter(self, name: str, value: Any) -> None:
        if name in self._dynamic_parameters:
            raise StaticParameterError(
                f"{type(self).__name__} '{self.name}': parameter '{name}' is already dynamic; it cannot also be static"
            )
        value = resolve(value)
        if isinstance(value, list):
            value = np.asarray(value)
        self._static_parameters[name] = value
        self._structure_changed()

    def declare_static_parameters(self, **params: Any) -> None:
        for name, value in params.items():
            self.declare_static_parameter(name, value)

    @property
    def dynamic_parameters(self) -> dict:
        """`{name: ParameterValue}`: each dynamic parameter's default, an array that is also a
        `Parameter` (`.get()`, `.set(v)` for the next `create_context`), as in Jaxonomy 3.1. A
        pytree parameter (`as_array=False`) is given as its value. A plain dict, so a pytree."""
        return parameter_values(self)

    def _set_parameter_default(self, name: str, value: Any) -> None:
        """`dynamic_parameters[name].set(value)`: a new default, same shape, for later contexts."""
        self._dynamic_parameters[name] = self._checked_value(name, value)
        self._parameter_sources.pop(name, None)

    @property
    def static_parameters(self) -> dict:
        return dict(self._static_parameters)

    @property
    def parameters(self) -> dict:
        out = dict(self._static_parameters)
        out.update(self._dynamic_parameters)
        return out

    def get_parameter(self, name: str) -> Any:
        if name in self._dynamic_parameters:
            return self._dynamic_parameters[name]
        if name in self._static_parameters:
            return self._static_parameters[name]
        self._raise_unknown_parameter(name)

    def list_parameters(self) -> dict:
        return self.parameters

    def _raise_unknown_parameter(self, name: str):
        known = sorted(self._dynamic_parameters) + sorted(self._static_parameters)
        raise ParameterError(
            f"{type(self).__name__} '{self.name}' has no parameter '{name}'; its parameters are {known or 'none'}"
        )

    def with_parameter(self, name: str, value: Any) -> "LeafSystem":
        """A copy of this block with a new default for one dynamic parameter."""
        if name in self._static_parameters:
            raise StaticParameterError(
                f"{type(self).__name__} '{self.name}': '{name}' is static; build a new block to change it"
            )
        if name not in self._dynamic_parameters:
            self._raise_unknown_parameter(name)
        new = self._checked_value(name, value)
        other = copy.copy(self)
        other._dynamic_parameters = dict(self._dynamic_parameters)
        other._dynamic_parameters[name] = new
        other._parameter_sources = {k: v for k, v in self._parameter_sources.items() if k != name}
        return other

    def _checked_value(self, name: str, value: Any) -> Any:
        """`value` as a new default of dynamic parameter `name`: the old dtype and shape (the old
        tree structure for a pytree parameter), or `ParameterError` naming both."""
        old = self._dynamic_parameters[name]
        if not hasattr(old, "dtype"):
            return same_tree_value(f"{type(self).__name__} '{self.name}'", name, old, value)
        new = promoted_value(old, resolve(value))
        if jnp.shape(new) != jnp.shape(old):
            raise ParameterError(
                f"{type(self).__name__} '{self.name}': parameter '{name}' ({self.name}.{name}) has shape "
                f"{jnp.shape(old)}, got a value of shape {jnp.shape(new)}; pass a value of the same shape")
        return new

    # -- reconfiguration (Jaxonomy 3.1's initialize) ----------------------------
    def initialize(self, **params: Any) -> None:
        """Reconfigure this block with new parameter values, in place (Jaxonomy 3.1).

        Values for constructor arguments rebuild the block's declarations (ports,
        states, events, parameters) as its constructor makes them, keeping its name,
        `system_id`, place in a diagram and fixed input values; the number of ports
        must not change while it is connected. Other dynamic parameters get a new
        default. Either way the change shows in contexts created afterwards.
        `block.initialize(**block.parameters)` rebuilds it unchanged.

        A block written for Jaxonomy 3.1 that overrides `initialize` to declare its
        states and events has it called by `create_context` with its parameters
        (once, and again after they change).

        Raises `ParameterError` for an unknown name, `StaticParameterError` for a
        static parameter that is not a constructor argument.
        """
        cls, args, kwargs = self.__dict__.get("_init_arguments", (type(self), (), {}))
        signature = inspect.signature(cls.__init__)
        named = {n for n, prm in signature.parameters.items()
                 if n != "self" and prm.kind in (prm.POSITIONAL_OR_KEYWORD, prm.KEYWORD_ONLY)}
        rebuild, defaults = {}, {}
        for name, value in params.items():
            if name in named:
                rebuild[name] = value
            elif name in self._dynamic_parameters:
                defaults[name] = value
            elif name in self._static_parameters:
                if not _same_value(self._static_parameters[name], resolve(value)):
                    raise StaticParameterError(
                        f"{type(self).__name__} '{self.name}': static parameter '{name}' is derived from the "
                        "constructor's arguments; pass those to initialize, or build a new block")
            else:
                self._raise_unknown_parameter(name)
        if rebuild:
            bound = signature.bind_partial(self, *args, **kwargs).arguments
            bound.pop("self", None)
            var_kw = next((n for n, prm in signature.parameters.items() if prm.kind is prm.VAR_KEYWORD), None)
            extra = bound.pop(var_kw, {}) if var_kw else {}
            self._rebuild(cls, signature, {**bound, **extra, **rebuild})
        for name, value in defaults.items():
            self._set_parameter_default(name, value)

    def _rebuild(self, cls: type, signature: inspect.Signature, arguments: dict) -> None:
        keep = {k: self.__dict__[k] for k in ("system_id", "parent", "_plan_cache") if k in self.__dict__}
        old_inputs, old_outputs = list(self.input_ports), list(self.output_ports)
        args, kwargs = _call_arguments(signature, arguments)
        self.__dict__["_init_arguments"] = (cls, args, kwargs)
        cls.__init__(self, *args, **kwargs)
        if keep.get("parent") is not None and (len(self.input_ports), len(self.output_ports)) != (
                len(old_inputs), len(old_outputs)):
            counts = (len(self.input_ports), len(self.output_ports))
            raise BuildError(f"{type(self).__name__} '{self.name}': initialize changed the number of ports "
                             f"from {(len(old_inputs), len(old_outputs))} to {counts} while the block is in "
                             f"diagram '{keep['parent'].name}'; build a new block and diagram instead")
        self.__dict__.update(keep)
        for old, new in zip(old_inputs, self.input_ports):
            new.fixed_value = old.fixed_value
        self.__dict__.pop("_initialized_with", None)
        self._structure_changed()

    def _run_initialize_hook(self) -> None:
        """Call a Jaxonomy 3.1-style `initialize` override with the block's parameters, when they
        differ from the last call's (so an unchanged block keeps its compiled plan)."""
        params = self.parameters
        last = self.__dict__.get("_initialized_with")
        if last is not None and last.keys() == params.keys() and all(
                _same_value(last[k], params[k]) for k in params):
            return
        try:
            self.initialize(**params)
        except JaxonomyError:
            raise
        except Exception as exc:  # 3.1 re-raises these as a StaticError naming the block
            raise BuildError(f"{type(self).__name__} '{self.name}': initialize failed: {exc}") from exc
        self.__dict__["_initialized_with"] = self.parameters

    # -- ports ------------------------------------------------------------------
    def declare_input_port(self, name: str | None = None, prerequisites_of_calc=None, units: Any = None) -> int:
        index = len(self.input_ports)
        name = name if name is not None else f"in_{index}"
        if name in self.ports:
            raise BuildError(f"{type(self).__name__} '{self.name}': port name '{name}' is already used")
        self.input_ports.append(InputPort(self, index, name, units))
        self._structure_changed()
        return index

    def _feedthrough(self, requires_inputs: Any, prerequisites_of_calc: Sequence | None) -> tuple[int, ...] | None:
        """Input indices a callback reads; None means "all inputs" (resolved lazily)."""
        if requires_inputs is None:
            if prerequisites_of_calc is None:
                requires_inputs = True
            else:
                tickets = set(prerequisites_of_calc)
                requires_inputs = bool(tickets & {DependencyTicket.u, DependencyTicket.all_sources})
                if not requires_inputs:  # tickets of single inputs: `input_ports[k].ticket`
                    requires_inputs = self._input_indices(tickets)
        if requires_inputs is True:
            return None
        if requires_inputs is False:
            return ()
        return tuple(int(i) for i in requires_inputs)

    def _input_indices(self, tickets: set) -> list[int] | bool:
        """Indices of this block's inputs whose `ticket` is among `tickets` (False: none)."""
        found = sorted(port.index for port in self.input_ports if port.ticket in tickets)
        return found or False

    def declare_output_port(
        self,
        callback: Callable | None = None,
        period: float | None = None,
        offset: float = 0.0,
        name: str | None = None,
        prerequisites_of_calc=None,
        default_value: Any = None,
        requires_inputs: Any = None,
        units: Any = None,
    ) -> int:
        index = len(self.output_ports)
        name = name if name is not None else f"out_{index}"
        if name in self.ports:
            raise BuildError(f"{type(self).__name__} '{self.name}': port name '{name}' is already used")
        port = OutputPort(self, index, name, units=units)
        self.output_ports.append(port)
        self.configure_output_port(index, callback, period, offset, prerequisites_of_calc, default_value,
                                   requires_inputs)
        return index

    def configure_output_port(self, index: int, callback, period=None, offset=0.0, prerequisites_of_calc=None,
                              default_value=None, requires_inputs=None) -> None:
        port = self.output_ports[index]
        period, offset = resolve(period), resolve(offset)
        if period is not None:
            # Sample-and-hold: the callback runs on a periodic event into a cache slot.
            cache_index = self.declare_cache(callback, period=period, offset=offset, default_value=default_value,
                                             requires_inputs=True if requires_inputs is None else requires_inputs)
            port.cache_index = cache_index
            port.callback = lambda time, state, *inputs, **params: state.cache[cache_index]
            port.feedthrough = ()
        else:
            port.callback = callback
            port.feedthrough = self._feedthrough(requires_inputs, prerequisites_of_calc)
        self._structure_changed()

    # -- states -----------------------------------------------------------------
    def declare_continuous_state(
        self,
        shape=None,
        default_value: Any = None,
        dtype=None,
        ode: Callable | None = None,
        mass_matrix: Any = None,
        as_array: bool = True,
        requires_inputs: bool = True,
        prerequisites_of_calc=None,
        project: Callable | None = None,
    ) -> None:
        default = _array_default("continuous state", self, default_value, shape, dtype or jnp.float64, as_array)
        if default is None:
            raise BuildError(f"{type(self).__name__} '{self.name}': continuous state needs a shape or default_value")
        default = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype=jnp.float64), default)
        mm = None
        if mass_matrix is not None:
            n = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(default))
            mm = np.asarray(mass_matrix, dtype=float)
            given = mm.shape
            if mm.ndim == 1 and mm.shape == (n,):
                mm = np.diag(mm)
            if mm.shape != (n, n):
                raise BuildError(
                    f"{type(self).__name__} '{self.name}': mass_matrix has shape {given}, "
                    f"expected ({n}, {n}) or ({n},) for {n} states"
                )
            if np.array_equal(mm, np.eye(n)):
                mm = None
        if prerequisites_of_calc is not None:
            tickets = set(prerequisites_of_calc)
            requires_inputs = bool(tickets & {DependencyTicket.u, DependencyTicket.all_sources}) or bool(
                self._input_indices(tickets))
        self._continuous = ContinuousStateSpec(default, ode, mm, bool(requires_inputs))
        self._project = project
        self._structure_changed()

    def declare_initial_state(self, solve: Callable, complete: Callable | None = None) -> None:
        """Declare how this block's initial state follows its parameters: `simulate` (and the first
        segment of `simulate_segment`, and each member of `simulate_batch`) calls
        `solve(time, state, **params) -> LeafState` once at t0, with the block's default state,
        when the context holds that default state; when the state was set by hand (it differs
        from the default), `complete(time, state, **params) -> LeafState` instead (say, algebraic
        rows re-solved for the given differential ones), or, with `complete=None`, the state is
        kept as it is. Both are traced JAX (one compile serves every value; `jax.grad` sees them)."""
        if not callable(solve) or (complete is not None and not callable(complete)):
            raise BuildError(f"{type(self).__name__} '{self.name}': declare_initial_state needs callables "
                             "solve(time, state, **params) and optionally complete(time, state, **params)")
        self._initial_state_fn = (solve, complete)
        self._structure_changed()

    def configure_continuous_state(self, *args, **kwargs) -> None:
        self.declare_continuous_state(*args, **kwargs)

    def declare_discrete_state(self, shape=None, default_value: Any = None, dtype=None, as_array=True, name=None):
        """Declare the discrete state. `default_value` may be a callable
        `f(*input_values) -> value`, resolved when a context is created (for
        blocks whose state takes the shape of their input)."""
        if callable(default_value) and not isinstance(default_value, (jnp.ndarray, np.ndarray)):
            self._discrete_default = default_value
        else:
            value = _array_default("discrete state", self, default_value, shape, dtype, as_array)
            if value is None:
                raise BuildError(f"{type(self).__name__} '{self.name}': discrete state needs a shape or default_value")
            self._discrete_default = value
        self._structure_changed()

    def declare_default_mode(self, mode: int) -> None:
        self._default_mode = int(mode)
        self._structure_changed()

    def declare_continuous_state_output(self, name: str | None = None) -> int:
        if self._continuous is None:
            raise BuildError(
                f"{type(self).__name__} '{self.name}': declare_continuous_state before declare_continuous_state_output"
            )
        return self.declare_output_port(
            lambda time, state, *inputs, **params: state.continuous_state, name=name, requires_inputs=False
        )

    def declare_mode_output(self, name: str | None = None) -> int:
        return self.declare_output_port(lambda time, state, *inputs, **params: state.mode, name=name,
                                        requires_inputs=False)

    def declare_cache(self, callback: Callable | None, period=None, offset=0.0, name=None,
                      prerequisites_of_calc=None, default_value=None, requires_inputs=True) -> int:
        index = len(self._caches)
        default = default_value if callable(default_value) else _array_default("cache", self, default_value)
        self._caches.append(CacheSpec(default, callback))
        if period is not None:
            self._periodic.append(PeriodicUpdate(callback, float(resolve(period)), float(resolve(offset)), index,
                                                 feedthrough=self._feedthrough(requires_inputs, prerequisites_of_calc)))
        self._structure_changed()
        return index

    # -- events -----------------------------------------------------------------
    def declare_periodic_update(self, callback: Callable | None = None, period: float | None = None,
                                offset: float | None = None, enable_tracing=None, absolute_time: bool = False) -> int:
        """A periodic update at t0 + offset + k*period (k = 0, 1, ...).

        With `absolute_time=True` the updates sit at offset + k*period on the
        absolute clock (the first one at or after t0): use it for edges at given
        times, such as a step at `step_time`. A period of `inf` fires once."""
        if period is None and callback is not None:
            raise BuildError(f"{type(self).__name__} '{self.name}': a periodic update needs a period")
        offset = 0.0 if offset is None else offset
        self._periodic.append(PeriodicUpdate(callback, _period(self, period), float(resolve(offset)),
                                             absolute=bool(absolute_time)))
        self._structure_changed()
        return len(self._periodic) - 1

    def configure_periodic_update(self, index: int, callback: Callable, period: float, offset: float = 0.0) -> None:
        self._periodic[index] = PeriodicUpdate(callback, _period(self, period), float(resolve(offset)))
        self._structure_changed()

    def declare_zero_crossing(
        self,
        guard: Callable,
        reset_map: Callable | None = None,
        start_mode: int | None = None,
        end_mode: int | None = None,
        direction: str = "crosses_zero",
        terminal: bool = False,
        name: str | None = None,
        enable_tracing=None,
        only_if_feeds_ode: bool = False,
        at_step_end: bool = False,
    ) -> int:
        """Declare a guard `g(t, state, *inputs, **params)` whose sign change (by `direction`) is an event.

        With `only_if_feeds_ode=True` the event exists only in a diagram where one of this block's
        outputs reaches a time derivative through direct feedthrough (the kink of Abs or MinMax):
        elsewhere nothing integrates across it, so locating it would only cost steps.

        With `at_step_end=True` the guard is a *step-end guard* (an FMU's step event): the loop
        evaluates it once per accepted step, at the step's end (and again after events and periodic
        updates), never at the points inside a step or during an event search. It fires when its value
        there has changed (by `direction`) since the previous step end, and its event is applied at that
        step's end time, with no location. A step cut short by another event ends at that event, where
        the guard is evaluated and may fire with it. See `jaxonomy/simulation/step_end.py`."""
        if direction not in DIRECTIONS:
            raise BuildError(
                f"{type(self).__name__} '{self.name}': zero-crossing direction {direction!r} is not one of {DIRECTIONS}"
            )
        if (start_mode is not None or end_mode is not None) and self._default_mode is None:
            raise BuildError(
                f"{type(self).__name__} '{self.name}': call declare_default_mode before a zero crossing with modes"
            )
        self._zero_crossings.append(
            ZeroCrossingEvent(guard, reset_map, direction, start_mode, end_mode, bool(terminal),
                              name or f"zc_{len(self._zero_crossings)}", bool(only_if_feeds_ode),
                              bool(at_step_end))
        )
        self._structure_changed()
        return len(self._zero_crossings) - 1

    # -- queries ----------------------------------------------------------------
    @property
    def has_mass_matrix(self) -> bool:
        return self._continuous is not None and self._continuous.mass_matrix is not None

    @property
    def mass_matrix(self) -> np.ndarray | None:
        """The mass matrix as a full (n, n) array: the identity when none (or the
        identity) was declared, a diagonal given as a vector as a matrix; None
        without continuous state."""
        if self._continuous is None:
            return None
        if self._continuous.mass_matrix is not None:
            return self._continuous.mass_matrix
        n = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(self._continuous.default))
        return np.eye(n)

    def eval_input(self, context: Any, port_index: int = 0) -> Any:
        """The value of input `port_index` at `context` (`input_ports[port_index].eval(context)`)."""
        return self.input_ports[port_index].eval(context)

    @property
    def continuous_state_default(self) -> Any:
        return None if self._continuous is None else self._continuous.default

    @property
    def zero_crossing_events(self) -> list[ZeroCrossingEvent]:
        """The zero-crossing events of this block in the diagram it belongs to (its outermost
        parent): the declared ones, less those `only_if_feeds_ode` where no output reaches an ODE."""
        if not any(z.only_if_feeds_ode for z in self._zero_crossings):
            return list(self._zero_crossings)
        from .plan import get_plan

        root: Any = self
        while root.parent is not None:
            root = root.parent
        plan = get_plan(root)
        i = plan.index[self.system_id]
        return [entry.event for entry in plan.zero_crossings if entry.leaf == i]

    @property
    def periodic_updates(self) -> list[PeriodicUpdate]:
        return list(self._periodic)

    def get_feedthrough(self) -> list[tuple[int, int]]:
        pairs = []
        for port in self.output_ports:
            ft = range(len(self.input_ports)) if port.feedthrough is None else port.feedthrough
            pairs.extend((i, port.index) for i in ft)
        return pairs

    @property
    def feedthrough_pairs(self) -> list[tuple[int, int]]:
        return self.get_feedthrough()

    def leaf_paths(self) -> dict:
        return {self.name: self}

    def leaves(self) -> list["LeafSystem"]:
        return [self]

    def resolve_parameter_path(self, path: str):
        return self, path

    # -- contexts ---------------------------------------------------------------
    def default_state(self) -> LeafState:
        """The state before deferred defaults (which need input values) are resolved."""
        discrete = self._discrete_default
        caches = tuple(c.default for c in self._caches)
        mode = None if self._default_mode is None else jnp.asarray(self._default_mode, dtype=jnp.int64)
        cont = None if self._continuous is None else self._continuous.default
        return LeafState(name=self.name, continuous_state=cont, discrete_state=discrete, mode=mode, cache=caches)

    def default_parameters(self) -> dict:
        params = dict(self._dynamic_parameters)
        for name, (source, dtype, as_array, first) in self._parameter_sources.items():
            value = _array_default(name, self, source, None, dtype, as_array, keep_integers=True)
            if jax.tree_util.tree_map(np.shape, value) != jax.tree_util.tree_map(np.shape, first):
                raise ParameterError(
                    f"{type(self).__name__} '{self.name}': Parameter {source.name or '<expr>'} now gives "
                    f"'{name}' shape {np.shape(value)}, but the block was built for {np.shape(first)}; set a "
                    "value of the same shape, or build the block again")
            params[name] = promoted_value(first, value) if as_array and hasattr(first, "dtype") else value
        return params

    def create_context(self, time: float = 0.0, check_types: bool = True) -> LeafContext:
        from .plan import resolve_deferred_defaults

        if type(self).initialize is not LeafSystem.initialize:
            self._run_initialize_hook()

        ctx = LeafContext(self, time_array(time), self.default_state(),
                          self.default_parameters())
        return resolve_deferred_defaults(self, ctx)

    def eval_time_derivatives(self, context: Any) -> Any:
        """This block's time derivative at `context`: its own context, or the root
        context of a diagram that contains it (its inputs then come through the diagram)."""
        from .plan import context_arrays, get_plan

        root = context.owning_system
        if root is self:
            return get_plan(self).derivatives_of_context(context)[0]
        plan = get_plan(root)
        if self.system_id not in plan.index:
            raise BuildError(f"{type(self).__name__} '{self.name}' is not part of '{root.name}'; pass its root context")
        t, states, params = context_arrays(plan, context)
        return plan.derivatives(t, states, params, plan.fixed_external_inputs())[plan.index[self.system_id]]


def _call_arguments(signature: inspect.Signature, arguments: dict) -> tuple[tuple, dict]:
    """(args, kwargs) that call a constructor with `arguments` (by name, as `bind` gives them).
    With a `*args` parameter, the values of `*args` and of the parameters before it go by
    position (by name they would clash with it); the rest by name."""
    arguments = dict(arguments)
    params = [p for n, p in signature.parameters.items() if n != "self"]
    var_pos = next((p.name for p in params if p.kind is p.VAR_POSITIONAL), None)
    if var_pos is None:
        return (), arguments
    args = []
    for p in params:
        if p.kind is p.VAR_POSITIONAL:
            args.extend(arguments.pop(var_pos, ()))
            break
        if p.name in arguments:
            args.append(arguments.pop(p.name))
        elif p.default is not p.empty:
            args.append(p.default)
        else:  # pragma: no cover - the constructor call recorded would have failed
            break
    return tuple(args), arguments


def _same_value(a: Any, b: Any) -> bool:
    try:
        return jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b) and all(
            np.shape(x) == np.shape(y) and bool(np.all(np.asarray(x) == np.asarray(y)))
            for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    except Exception:  # noqa: BLE001 - values that do not compare are different
        return a is b


def _period(block: LeafSystem, period: Any) -> float:
    value = float(resolve(period)) if period is not None else float("inf")
    if not value > 0:
        raise BuildError(f"{type(block).__name__} '{block.name}': period must be positive, got {value}")
    return value
