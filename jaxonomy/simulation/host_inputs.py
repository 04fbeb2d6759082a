"""The inputs of one run, normalised on the host before a program is looked up.

`prepare_inputs` checks the context and t_span and converts every state leaf
to a strongly typed array (`_conv`) and every parameter to the type its
default promotes it to (`_conv_param`: weakly typed parameters stay weak,
nothing is narrowed), so that a Python number never makes a program trace
again; `_resolve_recorded` turns
`recorded_signals={name: port}` into (leaf, port) indices of the plan. What
the conversions keep between calls lives on the plan, in one `HostCache`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import BuildError, OptionsError
from ..framework.leaf_system import LeafSystem
from ..framework.parameter_dtypes import parameter_type, promoted_type, weak_scalar
from ..framework.plan import context_arrays, get_plan
from ..framework.ports import OutputPort

__all__ = ["HostCache", "prepare_inputs"]


def _resolve_recorded(plan, recorded_signals) -> tuple[list[str], list[tuple[int, int]]]:
    if not recorded_signals:
        return [], []
    names, ports = [], []
    for name, port in recorded_signals.items():
        inner = port
        if not isinstance(inner, OutputPort):
            raise BuildError(f"recorded signal '{name}' must be an output port, got {type(port).__name__}")
        while not isinstance(inner.system, LeafSystem):
            inner = inner.inner
        if inner.system.system_id not in plan.index:
            raise BuildError(
                f"recorded signal '{name}': block '{inner.system.name}' is not part of '{plan.root.name}'"
            )
        names.append(str(name))
        ports.append((plan.index[inner.system.system_id], inner.index))
    return names, ports


_F64 = np.dtype(np.float64)
_ARRAY_TYPE = type(jnp.zeros(()))  # the concrete `jax.Array` class
_CONCRETE = frozenset({_ARRAY_TYPE, np.ndarray, np.float64})  # leaf types `_conv` returns for concrete values


def _conv(a, dtype=None):
    """A concrete leaf as a strongly typed array of `dtype` (a Python float never
    retraces); tracers pass through. NumPy arrays are handed to jit as they are.
    The common types are tested by exact type first: this runs for every leaf of
    every plain `simulate` call, and an `isinstance` against `jax.Array` (an
    abstract class) costs more than the conversion."""
    kind = type(a)
    if kind is float and (dtype is None or dtype == _F64):
        return np.float64(a)
    if kind is np.ndarray:
        if dtype is None:
            return a.astype(np.float64) if a.dtype == np.float32 else a
        return a if a.dtype == dtype else a.astype(dtype)
    if kind is _ARRAY_TYPE and (dtype is None or a.dtype == dtype) and not a.weak_type:
        return a
    if isinstance(a, jax.Array):
        if isinstance(a, jax.core.Tracer) or ((dtype is None or a.dtype == dtype) and not a.weak_type):
            return a
        return np.asarray(a, dtype=dtype or a.dtype)
    arr = np.asarray(a, dtype=dtype)
    if dtype is None and arr.dtype == np.float32:
        arr = arr.astype(np.float64)
    return arr


@dataclasses.dataclass(slots=True)
class HostCache:
    """What the simulator keeps on a plan between calls (`EvaluationPlan.host_cache`),
    dropped with the plan when the structure changes.

    - `param_dtypes`: per leaf, per parameter, the (dtype, weak) of its default, which a value
      is promoted with (`_conv_param`);
    - `weak_values`: weakly typed device scalars of the Python numbers seen (at most 256);
    - `time_values`: device scalars of the t_span numbers seen (at most 256);
    - `states_seen`: the state objects of the last call whose conversion changed nothing;
    - `last_call`: the last host call's inputs and program (`_LastHostCall`).
    """

    param_dtypes: tuple | None = None
    time_values: dict = dataclasses.field(default_factory=dict)
    weak_values: dict = dataclasses.field(default_factory=dict)
    states_seen: tuple | None = None
    last_call: Any = None


def _host_cache(plan) -> HostCache:
    cache = plan.host_cache
    if cache is None:
        cache = plan.host_cache = HostCache()
    return cache


def _param_types(plan) -> tuple:
    """Per leaf, per parameter: (dtype, weak) of its default (array parameters), or a pytree of dtypes."""
    cache = _host_cache(plan)
    if cache.param_dtypes is None:
        cache.param_dtypes = tuple(
            {k: parameter_type(v) if hasattr(v, "dtype") else
             jax.tree_util.tree_map(lambda a: np.asarray(a).dtype, v)
             for k, v in leaf.default_parameters().items()} for leaf in plan.leaves)
    return cache.param_dtypes


def _weak_value(plan, value, dtype):
    """A weakly typed device scalar of `value`, kept on the plan (at most 256): a Python number
    given for a weakly typed parameter must reach the program weak, or it would compile again."""
    cache = _host_cache(plan).weak_values
    key = (dtype, np.asarray(value, dtype=dtype).tobytes())  # bytes: -0.0 and NaN are values too
    out = cache.get(key)
    if out is None:
        out = weak_scalar(value, dtype)
        if isinstance(out, jax.core.Tracer):  # inside the user's `jit`: staged, never kept
            return out
        if len(cache) >= 256:
            cache.clear()
        cache[key] = out
    return out


def _conv_param(plan, value, target):
    """A parameter value as `simulate` hands it to the program: its type promoted with the
    default's (`target`, from `_param_types`), never narrowed (`parameter_dtypes`), a weak
    type kept weak. Exact-type fast paths first: this runs for every parameter of every
    plain call whose inputs changed."""
    if target is None:
        return _conv(value)
    if type(target) is not tuple:  # a pytree parameter: leaf by leaf
        try:
            return jax.tree_util.tree_map(_conv, value, target)
        except ValueError:
            return jax.tree_util.tree_map(_conv, value)
    dtype, weak = target
    kind = type(value)
    if kind is _ARRAY_TYPE and value.dtype == dtype and value.weak_type == weak:
        return value  # a default, or a value `with_parameter` made
    if kind is np.ndarray and value.dtype == dtype and not weak:
        return value
    if isinstance(value, jax.core.Tracer):
        return value
    new_dtype, new_weak = promoted_type(target, value)
    if new_weak and np.shape(value) == () and new_dtype.kind in "ifc":
        if kind is _ARRAY_TYPE and value.weak_type and value.dtype == new_dtype:
            return value
        return _weak_value(plan, value, new_dtype)
    if kind is _ARRAY_TYPE and not value.weak_type and value.dtype == new_dtype:
        return value
    return np.asarray(value, dtype=new_dtype)


def _time_value(plan, t):
    """t0 or tf as an array. Python numbers become device scalars kept on the plan
    (t_span values recur, and a jit input already on the device needs no copy);
    a value first seen inside the user's `jit` is staged there and never kept."""
    if isinstance(t, (float, int)) and not isinstance(t, bool):
        cache = _host_cache(plan).time_values
        value = cache.get(float(t))
        if value is None:
            value = jax.device_put(np.float64(t))  # no conversion to compile (`time_array`)
            if isinstance(value, jax.core.Tracer):  # inside the user's `jit`: staged, never kept
                return np.asarray(float(t), dtype=np.float64)
            if len(cache) >= 256:
                cache.clear()
            cache[float(t)] = value
        return value
    return _conv(t, np.float64)


def _conv_states(plan, states: tuple) -> tuple:
    """`_conv` on every state leaf. States are frozen; when the same state objects
    come back (a context reused, or `with_parameters` views of it) and converting
    them changed nothing, the previous result is reused without a tree walk."""
    cache = _host_cache(plan)
    seen = cache.states_seen
    if seen is not None and len(seen) == len(states) and all(a is b for a, b in zip(seen, states)):
        return states
    converted = jax.tree_util.tree_map(_conv, states)
    same = all(a is b for a, b in zip(jax.tree_util.tree_leaves(converted), jax.tree_util.tree_leaves(states)))
    cache.states_seen = states if same else None
    return converted


def _belongs_to(context, system) -> bool:
    """Whether `context` was made by `system` (or by a system sharing its programs)."""
    owner = context.owning_system
    return owner is system or getattr(owner, "_plan_cache", None) is system._plan_cache


def _check_t_span(t_span) -> None:
    """Refuse a NaN, infinite or reversed t_span given as numbers, before anything runs (they used to run
    until the state was blamed for going non-finite, or to integrate backwards). JAX values are left to
    the run, so nothing waits for the device here."""
    values = []
    for which, t in zip(("t0", "tf"), t_span):
        if isinstance(t, (int, float, np.number)) or (isinstance(t, np.ndarray) and t.shape == ()):
            value = float(t)
            if not np.isfinite(value):
                raise OptionsError(f"simulate: {which}={value} in t_span is not a "
                                 "finite time; give finite start and end times, e.g. t_span=(0.0, 10.0)")
            values.append(value)
    if len(values) == 2 and values[1] < values[0]:
        raise OptionsError(f"simulate: t_span=({values[0]!r}, {values[1]!r}) ends before it starts; give "
                         "(t0, tf) with tf >= t0")


def prepare_inputs(system, context, t_span):
    """Plan and normalised (t0, tf, states, params, ext) of one run."""
    if context is None:
        raise BuildError("simulate needs a context: pass system.create_context()")
    if not _belongs_to(context, system):
        raise BuildError(
            f"the context belongs to '{context.owning_system.name}', not to '{system.name}'; "
            "create it with system.create_context()"
        )
    if t_span is None or len(t_span) != 2:
        raise BuildError("simulate needs t_span=(t0, tf)")
    _check_t_span(t_span)
    plan = get_plan(system)
    _, states, params = context_arrays(plan, context)
    types = _param_types(plan)
    params = tuple({k: _conv_param(plan, v, types[i].get(k)) for k, v in p.items()} for i, p in enumerate(params))
    states = _conv_states(plan, states)
    t0, tf = (_time_value(plan, t) for t in t_span)
    ext = tuple(None if v is None else _conv(v) for v in plan.fixed_external_inputs())
    return plan, t0, tf, states, params, ext
