"""Contexts: the values (time, states, parameters) a system is evaluated at.

Contexts are pytrees. The `with_*` methods return copies; the one mutable
part is the `parameters` dict of a leaf context, so that the idiom
`ctx.parameters["k"] = value` works inside a function being differentiated.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from typing import TYPE_CHECKING, Any, Iterable

import jax
import jax.numpy as jnp
import numpy as np

from .errors import ParameterError
from .parameter_dtypes import declared_value, promoted_value
from .state import LeafState

if TYPE_CHECKING:  # pragma: no cover
    from .diagram import Diagram
    from .leaf_system import LeafSystem

__all__ = ["LeafContext", "DiagramContext", "as_parameter_value", "time_array"]


def _host_scalar(value, dtype) -> np.ndarray:
    """A read-only NumPy scalar array: about 0.3 us to make, where a device
    scalar costs 40-50 us on a 2-core CPU host. Read-only keeps contexts
    immutable; the simulator puts it on the device with its other inputs."""
    out = np.array(value, dtype=dtype)
    out.flags.writeable = False
    return out


def time_array(time) -> Any:
    """A context's time as a float64 array: a Python or NumPy number becomes a
    host scalar (`_host_scalar`; `jnp.asarray(x, dtype=float64)` would also
    compile a conversion the first time in a process), a JAX array or tracer
    stays one."""
    if isinstance(time, (float, int, np.floating, np.integer)) and not isinstance(time, (bool, np.bool_)):
        return _host_scalar(time, np.float64)
    return jnp.asarray(time, dtype=jnp.float64)


def same_tree_value(owner: str, name: str, old: Any, value: Any) -> Any:
    """`value` for a pytree parameter `old` (declared with `as_array=False`): kept as it is (under
    `jit` its leaves are tracers) when it has `old`'s tree structure and leaf shapes; otherwise
    `ParameterError` naming `owner` and the parameter."""
    old_tree, new_tree = jax.tree_util.tree_structure(old), jax.tree_util.tree_structure(value)
    old_shapes = [jnp.shape(a) for a in jax.tree_util.tree_leaves(old)]
    new_shapes = [jnp.shape(a) for a in jax.tree_util.tree_leaves(value)]
    if old_tree != new_tree or old_shapes != new_shapes:
        raise ParameterError(
            f"{owner}: parameter '{name}' is a {type(old).__name__} pytree {old_tree} with leaf shapes "
            f"{old_shapes}; got {new_tree} with {new_shapes}; pass a value of the same structure")
    return value


def as_parameter_value(name: str, old: Any, value: Any, owner: str = "context") -> Any:
    """`value` as the new value of parameter `name`, which holds `old`: promoted with it, never
    narrowed (`parameter_dtypes.promoted_value`: `Gain(2)` given 0.5 holds a float, a Python
    number stays weakly typed). A pytree parameter (`old` not an array) keeps the new value as
    it is (`same_tree_value`)."""
    if old is not None and not hasattr(old, "dtype") and type(old) not in (bool, int, float, complex) and \
            jax.tree_util.treedef_is_leaf(jax.tree_util.tree_structure(old)) is False:
        return same_tree_value(owner, name, old, value)
    try:
        return promoted_value(old, value) if old is not None else declared_value(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{owner}: parameter '{name}': cannot use value {value!r}: {exc}; pass a number "
                             "or an array") from None


class LeafContext:
    """Time, `LeafState` and dynamic parameters of one block."""

    __slots__ = ("owning_system", "time", "state", "parameters")

    def __init__(self, owning_system: "LeafSystem", time: Any, state: LeafState, parameters: dict):
        self.owning_system = owning_system
        self.time = time
        self.state = state
        self.parameters = parameters

    # -- pytree ---------------------------------------------------------------
    def _tree_flatten(self):
        return (self.time, self.state, self.parameters), self.owning_system

    @classmethod
    def _tree_unflatten(cls, system, children):
        time, state, params = children
        return cls(system, time, state, dict(params))

    # -- access ---------------------------------------------------------------
    @property
    def system_id(self) -> int:
        return self.owning_system.system_id

    def __getitem__(self, system_id: Any) -> "LeafContext":
        if system_id == self.owning_system.system_id:
            return self
        _reject_port_index(system_id)
        raise KeyError(f"context of '{self.owning_system.name}' has no subcontext {system_id!r}")

    @property
    def continuous_state(self) -> Any:
        return self.state.continuous_state

    @property
    def discrete_state(self) -> Any:
        return self.state.discrete_state

    @property
    def mode(self) -> Any:
        return self.state.mode

    @property
    def cache(self) -> tuple:
        return self.state.cache

    @property
    def num_continuous_states(self) -> int:
        """Number of scalar continuous states."""
        return self.state.num_continuous_states

    def _replace(self, **changes) -> "LeafContext":
        fields = dict(time=self.time, state=self.state, parameters=dict(self.parameters))
        fields.update(changes)
        return LeafContext(self.owning_system, fields["time"], fields["state"], fields["parameters"])

    def with_state(self, state: LeafState) -> "LeafContext":
        return self._replace(state=state)

    def with_continuous_state(self, value: Any) -> "LeafContext":
        if self.state.continuous_state is None:
            raise ParameterError(f"block '{self.owning_system.name}' has no continuous state to set")
        return self._replace(state=self.state.with_continuous_state(value))

    def with_discrete_state(self, value: Any) -> "LeafContext":
        if self.state.discrete_state is None:
            raise ParameterError(f"block '{self.owning_system.name}' has no discrete state to set")
        return self._replace(state=self.state.with_discrete_state(value))

    def with_mode(self, mode: Any) -> "LeafContext":
        return self._replace(state=self.state.with_mode(mode))

    def with_time(self, time: Any) -> "LeafContext":
        return self._replace(time=time_array(time))

    def with_parameter(self, name: str, value: Any) -> "LeafContext":
        return self.with_parameters({name: value})

    def with_parameters(self, values: dict) -> "LeafContext":
        params = dict(self.parameters)
        for name, value in values.items():
            if name not in params:
                self.owning_system._raise_unknown_parameter(name)
            block = self.owning_system
            new = as_parameter_value(name, params[name], value, f"{type(block).__name__} '{block.name}'")
            old_shape, new_shape = getattr(params[name], "shape", None), getattr(new, "shape", None)
            if old_shape is not None and new_shape is not None and tuple(old_shape) != tuple(new_shape):
                block = self.owning_system
                raise ParameterError(
                    f"{type(block).__name__} '{block.name}': parameter '{name}' ({block.name}.{name}) has shape "
                    f"{tuple(old_shape)}, got a value of shape {tuple(new_shape)}; pass a value of the same shape "
                    "(a new shape is a new structure: build the block with it)")
            params[name] = new
        return self._replace(parameters=params)

    def __repr__(self) -> str:
        return f"LeafContext({self.owning_system.name!r}, time={self.time})"


class DiagramContext:
    """Time plus one `LeafContext` per leaf block of a (nested) diagram."""

    __slots__ = ("owning_system", "time", "subcontexts")

    def __init__(self, owning_system: "Diagram", time: Any, subcontexts: dict):
        self.owning_system = owning_system
        self.time = time
        self.subcontexts = subcontexts

    def _tree_flatten(self):
        keys = tuple(self.subcontexts)
        return (self.time, tuple(self.subcontexts[k] for k in keys)), (self.owning_system, keys)

    @classmethod
    def _tree_unflatten(cls, aux, children):
        system, keys = aux
        time, subs = children
        return cls(system, time, dict(zip(keys, subs)))

    def __getitem__(self, system_id: Any):
        if system_id == self.owning_system.system_id:
            return self
        _reject_port_index(system_id)
        try:
            return self.subcontexts[system_id]
        except KeyError:
            raise KeyError(
                f"diagram '{self.owning_system.name}' has no leaf block with system_id {system_id!r}; "
                "index the context with `block.system_id` of a leaf block in this diagram"
            ) from None

    def _leaf_items(self, field: str) -> list:
        return [getattr(c.state, field) for c in self.subcontexts.values() if getattr(c.state, field) is not None]

    @property
    def continuous_state(self) -> list:
        return self._leaf_items("continuous_state")

    @property
    def discrete_state(self) -> list:
        return self._leaf_items("discrete_state")

    @property
    def mode(self) -> list:
        return self._leaf_items("mode")

    @property
    def continuous_subcontexts(self) -> list:
        return [c for c in self.subcontexts.values() if c.state.continuous_state is not None]

    @property
    def num_continuous_states(self) -> int:
        """Total number of scalar continuous states of all leaves."""
        return sum(c.state.num_continuous_states for c in self.subcontexts.values())

    def _replace_subs(self, subs: dict, time: Any = None) -> "DiagramContext":
        return DiagramContext(self.owning_system, self.time if time is None else time, subs)

    def with_subcontext(self, system_id: Any, context: LeafContext) -> "DiagramContext":
        if system_id not in self.subcontexts:
            self[system_id]  # raises the helpful KeyError
        subs = dict(self.subcontexts)
        subs[system_id] = context
        return self._replace_subs(subs)

    def _with_leaf_list(self, field: str, values: Iterable) -> "DiagramContext":
        values = list(values)
        subs = dict(self.subcontexts)
        owners = [k for k, c in subs.items() if getattr(c.state, field) is not None]
        if len(values) != len(owners):
            raise ParameterError(
                f"expected a list of {len(owners)} {field} values (one per block that has one), got {len(values)}"
            )
        setter = {"continuous_state": "with_continuous_state", "discrete_state": "with_discrete_state",
                  "mode": "with_mode"}[field]
        for key, value in zip(owners, values):
            subs[key] = getattr(subs[key], setter)(value)
        return self._replace_subs(subs)

    def with_continuous_state(self, values: Iterable) -> "DiagramContext":
        return self._with_leaf_list("continuous_state", values)

    def with_discrete_state(self, values: Iterable) -> "DiagramContext":
        return self._with_leaf_list("discrete_state", values)

    def with_mode(self, values: Iterable) -> "DiagramContext":
        return self._with_leaf_list("mode", values)

    def with_time(self, time: Any) -> "DiagramContext":
        return self._replace_subs(dict(self.subcontexts), time=time_array(time))

    @property
    def parameters(self) -> "DiagramParameters":
        """Every dynamic parameter by dot path, `{"block.param": value}`.

        Assignment writes through to the block's context, like the leaf idiom:
        `ctx.parameters["plant.k"] = 2.0`."""
        return DiagramParameters(self)

    def with_parameter(self, path: str, value: Any) -> "DiagramContext":
        return self.with_parameters({path: value})

    def with_parameters(self, values: dict) -> "DiagramContext":
        """Copy with parameters replaced, addressed by dot path `"block.param"`, or by the name of a
        diagram-level parameter (`"k"`, `"sub.k"`: every block parameter built from it follows;
        framework/diagram_parameters.py)."""
        subs = dict(self.subcontexts)
        for path, value in self.owning_system.expand_diagram_parameters(values).items():
            leaf, name = self.owning_system.resolve_parameter_path(path)
            subs[leaf.system_id] = subs[leaf.system_id].with_parameter(name, value)
        return self._replace_subs(subs)

    def find_context_with_path(self, path: list[str] | str) -> LeafContext:
        if isinstance(path, str):
            path = path.split(".")
        system = self.owning_system.find_system_with_path(".".join(path))
        return self.subcontexts[system.system_id]

    def __repr__(self) -> str:
        return f"DiagramContext({self.owning_system.name!r}, time={self.time}, leaves={len(self.subcontexts)})"


class DiagramParameters(MutableMapping):
    """The write-through `{"block.param": value}` view of a diagram context."""

    def __init__(self, context: DiagramContext):
        self._context = context

    def _paths(self) -> dict:
        out = {}
        for path, leaf in self._context.owning_system.leaf_paths().items():
            for name in self._context.subcontexts[leaf.system_id].parameters:
                out[f"{path}.{name}"] = (leaf.system_id, name)
        return out

    def __getitem__(self, path: str) -> Any:
        leaf, name = self._context.owning_system.resolve_parameter_path(path)
        return self._context.subcontexts[leaf.system_id].parameters[name]

    def __setitem__(self, path: str, value: Any) -> None:
        leaf, name = self._context.owning_system.resolve_parameter_path(path)
        self._context.subcontexts[leaf.system_id].parameters[name] = value

    def __delitem__(self, path: str) -> None:
        raise TypeError("parameters cannot be deleted from a context")

    def __iter__(self):
        return iter(self._paths())

    def __len__(self) -> int:
        return len(self._paths())

    def __repr__(self) -> str:
        return repr(dict(self.items()))


def _reject_port_index(key: Any) -> None:
    from .ports import PortBase

    if isinstance(key, PortBase):
        raise TypeError(
            f"a context is indexed by system_id, not by a port; to read port '{key.name}' use port.eval(context)"
        )


jax.tree_util.register_pytree_node(LeafContext, LeafContext._tree_flatten, LeafContext._tree_unflatten)
jax.tree_util.register_pytree_node(DiagramContext, DiagramContext._tree_flatten, DiagramContext._tree_unflatten)
