"""`simulate`: a thin host function over programs compiled once per structure.

A `Program` is keyed by the plan (the diagram's structure), the static
options, the recorded ports and the shapes of the state and parameters --
never by values. Parameters, initial states, t0 and tf are traced arrays, so a
new value never compiles again. Programs live on the system
(`system._plan_cache`), not in a process-wide table.

Two ways to run:
- host mode (no tracers in the inputs): a compiled `advance` runs the loop
  until its recording buffer is full or the run ends; the host concatenates
  chunks, so nothing is ever dropped, and raises clear errors on failure;
- traced mode (inside the user's `jit`, `grad`, `vmap`): one fixed-size
  program, a nested checkpointed loop for reverse mode; failures raise through
  `equinox.error_if`.
"""

from __future__ import annotations

import dataclasses
import threading
from itertools import chain
from typing import Any, Callable, NamedTuple
from operator import is_
from time import monotonic

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import (
    BufferFullError,
    BuildError,
    OptionsError,
    SimulationError,
    StepBudgetExceededError,
    ZenoError,
)
from ..framework.leaf_system import LeafSystem
from ..framework.plan import context_arrays, context_from_arrays, flat_mass_matrix, get_plan
from ..framework.ports import OutputPort
from ..precision import require_float64
from .carry import CarryPack, IntegerPack, Status
from .errors import remap_errors
from .host_output import HostOutput
from .hybrid_loop import HybridLoop
from .options import SimulatorOptions, resolve_solver_name
from .solvers import make_solver
from .results import ResultsOptions, SimulationResults, SimulationStats

__all__ = ["simulate", "simulate_segment", "Program", "compile_count", "get_program", "prepare_inputs"]

# Host chunks: a run past this many rows takes another call of the same program; each
# chunk's buffers are zeroed and copied out whole, so a short run pays for larger ones
# (bench/README.md, "Host path").
_DEFAULT_CHUNK_ROWS = 1024
_DEFAULT_TRACED_ROWS = 2048
_DEFAULT_REVERSE_STEPS = 4096
_CHUNK_ITERATIONS = 50_000  # host runs return between chunks (progress, wall-time limit)
_DEFAULT_OPTIONS = SimulatorOptions()


def _is_traced(tree) -> bool:
    if isinstance(tree, tuple) and all(v is None for v in tree):  # no external inputs: the usual case
        return False
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


class Program:
    """The compiled functions for one structure and one set of static options."""

    def __init__(self, plan, states, options: SimulatorOptions, record_ports, mode: str):
        self.plan = plan
        self.options = options
        # "host", "forward" (traced, lax loop), "reverse" (checkpointed loop) or "batch" (`simulate_batch`)
        self.mode = mode
        mass = flat_mass_matrix(plan, states)
        self.solver_name = resolve_solver_name(options.ode_solver_method, mass is not None)
        solver = make_solver(self.solver_name, options, mass, reverse=mode == "reverse")
        if mode == "host":
            rows = options.buffer_length or _DEFAULT_CHUNK_ROWS
        else:
            rows = options.buffer_length or _DEFAULT_TRACED_ROWS
        if mode == "reverse" and not options.max_steps:
            options = options.replace(max_steps=max(_DEFAULT_REVERSE_STEPS, 20 * (options.max_major_steps or 0)))
        self.loop = HybridLoop(plan, states, solver, options, record_ports, rows,
                               differentiable_events=(mode != "host"), staged=mode in ("host", "forward"))
        self.trace_count = 0
        # Host programs: the `CarryPack` and the layout of the one output array
        # (`HostOutput`), set by `_layout` before the program is traced.
        self.pack = None
        self.out = None
        self._host_entries = {}
        # Threads (an MCP server's workers) may ask for the same entry at once: one
        # of them sets up the layout, and `pack`/`out` are never unset once set.
        self._entry_lock = threading.Lock()

    def host_entry(self, tree, t0, tf, origin, leaves):
        """(run, blank): the compiled host program for inputs flattened to `tree`, and
        the array that starts a run. `run(t0, tf, origin, prev, *leaves)` runs one
        chunk: from t0 when `prev` is `blank`, else on from the chunk `prev` returned.
        One program does both, so a long run compiles once. A flat argument list
        dispatches faster than nested pytrees (bench/README.md, "Host path")."""
        entry = self._host_entries.get(tree)
        if entry is None:
            with self._entry_lock:
                entry = self._host_entries.get(tree)
                if entry is None:
                    entry = self._host_entries[tree] = self._new_host_entry(tree, t0, tf, origin, leaves)
        return entry

    def _new_host_entry(self, tree, t0, tf, origin, leaves):
        def flat(t0, tf, origin, prev, *leaves):
            states, params, ext = jax.tree_util.tree_unflatten(tree, leaves)
            return self._run_impl(t0, tf, states, params, ext, origin, prev)

        def layout(t0, tf, origin, *leaves):
            states, params, ext = jax.tree_util.tree_unflatten(tree, leaves)
            return self._layout(t0, tf, states, params, ext, origin)

        size = jax.eval_shape(layout, t0, tf, origin, *leaves).shape
        blank = np.zeros(size)
        blank[0] = -1.0  # the header's status: no chunk ran yet
        return jax.jit(flat), jax.device_put(blank)

    def _loop(self, carry, t0, tf, params, ext):
        return self.loop.run(carry, t0, tf, params, ext)

    def _host_out(self, carry):
        """The packed carry, the recording buffers and the final states, in one
        float64 array (`host_output.py`: every output array of a call costs the
        host time). The stage is not handed over: a chunk ends flushed,
        and the next one starts with an empty stage."""
        return self.out.encode(carry, self._host_arrays(carry, self.pack)[0])

    def _host_arrays(self, carry, pack):
        """(arrays, number of buffers, final states): what a chunk hands back."""
        buffers = [carry.buf_t, *carry.buf_y] if self.loop.recording else []
        states = self.loop.join(carry.xc, carry.rest)
        return [*pack.pack(carry), *buffers, *jax.tree_util.tree_leaves(states)], len(buffers), states

    def _layout(self, t0, tf, states, params, ext, origin):
        """The output of a chunk that ran no iteration: traced (by `jax.eval_shape`)
        only to set up `pack` and `out` before the program itself is traced. They
        depend on the structure alone, so a second layout sets equal ones."""
        carry = self.loop.init(t0, tf, states, params, ext, origin=origin)
        pack = CarryPack(carry)
        arrays, n_buffers, final = self._host_arrays(carry, pack)
        out = HostOutput(pack, arrays, n_buffers, final)
        self.pack, self.out = pack, out
        return out.encode(carry, arrays)

    def _run_impl(self, t0, tf, states, params, ext, origin, prev):
        """One host chunk: init and the first chunk when `prev` is the blank array
        (one dispatch for most runs), else the next chunk from `prev`, the previous
        chunk's output. The loop counts periodic ticks from `origin`, or from t0 when
        it is None (a plain run: None is no input at all, so the common program has
        one argument less)."""
        self.trace_count += 1
        carry = self.loop.init(t0, tf, states, params, ext, isolate=True, origin=origin,
                               resume=(prev[0] >= 0, lambda: self.out.decode_packs(prev)))
        t0 = t0 if origin is None else origin
        carry = carry._replace(iter_stop=carry.n_iter + _CHUNK_ITERATIONS)
        return self._host_out(self._loop(carry, t0, tf, params, ext))

    def run_traced(self, t0, tf, states, params, ext, origin=None):
        loop = self.loop
        carry = loop.init(t0, tf, states, params, ext, origin=origin)
        t0 = t0 if origin is None else origin  # the loop's time base from here on
        if self.mode == "reverse":
            import equinox.internal as eqxi

            # Only the integer leaves are packed: equinox tracks which float leaves are
            # perturbed, and packing them with the state changed the derivative.
            # equinox's "bounded" loop: nested scans, each level checkpointed, at most
            # `max_checkpoints` (the base) steps per level. Its "checkpointed" loop (online
            # treeverse) gave gradients through an enabled subsystem 3e-4 off when a
            # callback closed over a device array, for some checkpoint counts only
            # (tests/simulation/test_autodiff_constants.py); the bounded loop matches
            # forward mode there, compiles faster and peaks lower.
            split = IntegerPack(carry)
            state = eqxi.while_loop(
                lambda st: loop.cond(split.join(st), tf),
                lambda st: split.split(loop.body_flat(split.join(st), t0, tf, params, ext)),
                split.split(carry), max_steps=loop.max_steps, kind="bounded",
                base=self.options.max_checkpoints or 16)
            carry = split.join(state)
        else:
            carry = loop.run(carry, t0, tf, params, ext)
        # Still running means the buffer filled up (or the reverse-mode loop hit max_steps).
        status = jnp.where((carry.status == Status.RUNNING) & loop.recording & (carry.idx + 2 > loop.B),
                           Status.BUFFER_FULL,
                           jnp.where(carry.status == Status.RUNNING, Status.MAX_STEPS, carry.status))
        return carry._replace(status=status)


def get_program(system, plan, states, params, options, record_ports, mode, flat=None) -> Program:
    # Under float32 (jax_enable_x64 off, or `precision_policy("float32")`) the
    # int64 tick counts cannot exist; say so rather than fail deep in a trace.
    require_float64(f"simulating '{system.name}' (time is kept in int64 ticks)")
    leaves, treedef = flat if flat is not None else jax.tree_util.tree_flatten((states, params))
    # Leaves are arrays here (`prepare_inputs`); tracers have shape and dtype too.
    shapes = tuple((a.shape, a.dtype) for a in leaves)
    key = ("program", options, tuple(record_ports), mode, treedef, shapes)
    cache = system._plan_cache
    program = cache.get(key)
    if program is None:
        program = Program(plan, states, options, record_ports, mode)
        cache[key] = program
    return program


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

    - `param_dtypes`: per leaf, per parameter, the dtype values are converted to;
    - `time_values`: device scalars of the t_span numbers seen (at most 256);
    - `states_seen`: the state objects of the last call whose conversion changed nothing;
    - `last_call`: the last host call's inputs and program (`_LastHostCall`).
    """

    param_dtypes: tuple | None = None
    time_values: dict = dataclasses.field(default_factory=dict)
    states_seen: tuple | None = None
    last_call: Any = None


def _host_cache(plan) -> HostCache:
    cache = plan.host_cache
    if cache is None:
        cache = plan.host_cache = HostCache()
    return cache


def _param_dtypes(plan) -> tuple:
    """Per leaf, per parameter: the dtype (array parameters) or a pytree of dtypes."""
    cache = _host_cache(plan)
    if cache.param_dtypes is None:
        cache.param_dtypes = tuple({k: jax.tree_util.tree_map(lambda a: np.asarray(a).dtype, v)
                                    for k, v in leaf.default_parameters().items()} for leaf in plan.leaves)
    return cache.param_dtypes


def _conv_param(value, dtypes):
    if isinstance(dtypes, np.dtype) or dtypes is None:
        return _conv(value, dtypes)
    try:  # a structured parameter (NamedTuple, dict): convert leaf by leaf
        return jax.tree_util.tree_map(_conv, value, dtypes)
    except ValueError:
        return jax.tree_util.tree_map(_conv, value)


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
    dtypes = _param_dtypes(plan)
    params = tuple({k: _conv_param(v, dtypes[i].get(k)) for k, v in p.items()} for i, p in enumerate(params))
    states = _conv_states(plan, states)
    t0, tf = (_time_value(plan, t) for t in t_span)
    ext = tuple(None if v is None else _conv(v) for v in plan.fixed_external_inputs())
    return plan, t0, tf, states, params, ext


@remap_errors
def simulate(
    system,
    context,
    t_span=None,
    options: SimulatorOptions | None = None,
    results_options=None,
    recorded_signals: dict | None = None,
    postprocess: bool = True,
    flatten: bool = False,
    *,
    tspan=None,
) -> SimulationResults:
    """Simulate `system` (a `LeafSystem` or `Diagram`) from `context` over `t_span`.

    Returns `SimulationResults(context, time, outputs, ...)`; `time` and
    `outputs` are None unless `recorded_signals={name: port}` is given. Works
    under `jax.jit`, `jax.grad` (set `enable_autodiff=True`), `jax.jacfwd`
    (`diff_mode="forward"`) and `jax.vmap`.

    Raises `StepBudgetExceededError`, `SimulationError` (non-finite state,
    step-size underflow), `ZenoError`, or `BufferFullError` (traced mode only).
    Any other exception (say an IndexError in a block callback) comes out as a
    `SimulationError` naming the innermost block (`simulation/errors.py`; also an
    instance of the original class); `JAXONOMY_VERBOSE_TRACEBACK=1` lets it through.
    """
    if t_span is None:
        t_span = tspan
    if options is not None and options.save_time_series and not recorded_signals:
        raise OptionsError("SimulatorOptions(save_time_series=True) needs recorded_signals={name: port}: "
                           "simulate records the signals it is given")
    if results_options is not None or postprocess is not True or flatten is not False:
        return _simulate_with_results_options(system, context, t_span, options, results_options,
                                              recorded_signals, postprocess, flatten)
    return _simulate(system, context, t_span, options, recorded_signals, None)


def _simulate_with_results_options(system, context, t_span, options, results_options, recorded_signals,
                                   postprocess, flatten) -> SimulationResults:
    """`simulate` with the Jaxonomy 3.1 result arguments: `results_options` works
    (`ResultsOptions`); `postprocess=False` and `flatten=True` raise."""
    if postprocess is not True:
        raise OptionsError(f"simulate(postprocess={postprocess!r}) is not supported: results always come back as "
                           "arrays trimmed to the recorded samples; drop the argument")
    if flatten is not False:
        raise OptionsError(f"simulate(flatten={flatten!r}) is not supported: outputs keep each signal's shape "
                           "(T, ...); drop the argument and reshape the arrays you need")
    if not isinstance(results_options, ResultsOptions):
        raise OptionsError(f"simulate(results_options=...) needs a ResultsOptions, got {type(results_options).__name__}")
    options = results_options.simulator_options(options or _DEFAULT_OPTIONS)
    results = _simulate(system, context, t_span, options, recorded_signals, None)
    if results_options.fixed_results_interval is None:
        return results
    t0, tf = (float(t) for t in t_span)
    return results_options.resample(results, t0, tf)


@remap_errors
def simulate_segment(system, context, t_span, tick_origin, options: SimulatorOptions | None = None,
                     recorded_signals: dict | None = None) -> SimulationResults:
    """`simulate` over `t_span` as a segment of a run that started at `tick_origin`:
    periodic updates declared relative to the start tick at tick_origin + offset +
    k*period, and one-shot updates before `t_span[0]` do not fire again. Chaining
    segments gives the run that one `simulate` from `tick_origin` would."""
    return _simulate(system, context, t_span, options, recorded_signals, tick_origin)


class _LastHostCall:
    """The last host-mode call on a plan: its raw inputs, their conversions, its program.

    A plain `simulate` spends most of its Python time converting the context's
    leaves and looking up the program (bench/README.md, "Host path").
    When the next call brings the same objects -- the same context again, or one
    sharing its states, parameter values and fixed inputs -- with the same
    options and recorded ports, that work is reused. Leaves are compared by
    identity, so a value written into a context (`ctx.parameters["k"] = v`) is a
    new object and is converted afresh. Holds the last inputs alive until the
    next call on the plan. Written for speed: this runs on every plain call."""

    __slots__ = ("raw_states", "raw_values", "raw_lens", "raw_ext", "options", "recorded", "names", "ports",
                 "params", "ext", "leaves", "run", "blank", "program", "t_span", "times")

    def __init__(self, plan, context, options, recorded_signals, names, ports, states, params, ext, program,
                 t_span, times, origin):
        _, self.raw_states, raw_params = context_arrays(plan, context)
        # Parameter values in declaration order (the dicts are writable: keep the values).
        self.raw_values = tuple(chain.from_iterable(map(dict.values, raw_params)))
        self.raw_lens = tuple(map(len, raw_params))
        self.raw_ext = plan.fixed_external_inputs()
        self.options = options
        self.recorded = None if recorded_signals is None else dict(recorded_signals)
        self.names, self.ports, self.params, self.ext, self.program = names, ports, params, ext, program
        self.leaves, tree = jax.tree_util.tree_flatten((states, params, ext))
        self.run, self.blank = program.host_entry(tree, *times, origin, self.leaves)
        # t_span as Python floats, with their arrays; None unless both were floats.
        self.t_span = tuple(t_span) if all(type(t) is float for t in t_span) else None
        self.times = times

    def matches(self, raw_states, raw_params, raw_ext, options, recorded_signals) -> bool:
        """The same objects as last time (identity, compared in C-level loops:
        this runs on every call), options equal, the same recorded ports."""
        if options is not self.options and options != self.options:
            return False
        if len(raw_states) != len(self.raw_states) or not all(map(is_, raw_states, self.raw_states)):
            return False
        if not all(map(is_, raw_ext, self.raw_ext)) or tuple(map(len, raw_params)) != self.raw_lens:
            return False
        if not all(map(is_, chain.from_iterable(map(dict.values, raw_params)), self.raw_values)):
            return False
        recorded = self.recorded
        if recorded_signals is None or recorded is None:
            return recorded_signals is None and recorded is None
        # Ports compare by identity (they define no equality).
        return recorded_signals == recorded


class HostCall(NamedTuple):
    """One host run: the program and its compiled entry (`run`, `blank`, from
    `Program.host_entry`), the flat input `leaves`, and what the results are built
    from (plan, context, recorded names, t0, tf, params, external inputs, tick origin)."""

    program: Program
    run: Callable
    blank: Any
    leaves: list
    plan: Any
    context: Any
    names: list
    t0: Any
    tf: Any
    params: tuple
    ext: tuple
    origin: Any


def _reuse_last_host_call(system, context, t_span, options, recorded_signals, tick_origin) -> HostCall | None:
    """The `HostCall` of this call when it repeats the last host call's inputs
    (`_LastHostCall`), else None."""
    if context is None or t_span is None or len(t_span) != 2 or not _belongs_to(context, system):
        return None
    plan = get_plan(system)
    cache = plan.host_cache
    last = None if cache is None else cache.last_call
    if last is None:
        return None
    _, raw_states, raw_params = context_arrays(plan, context)
    if not last.matches(raw_states, raw_params, plan.fixed_external_inputs(), options, recorded_signals):
        return None
    span = last.t_span
    if span is not None and type(t_span[0]) is float and type(t_span[1]) is float and \
            t_span[0] == span[0] and t_span[1] == span[1]:
        t0, tf = last.times
    else:
        t0, tf = (_time_value(plan, t) for t in t_span)
        if isinstance(t0, jax.core.Tracer) or isinstance(tf, jax.core.Tracer):
            return None
    origin = None if tick_origin is None else _time_value(plan, tick_origin)
    if isinstance(origin, jax.core.Tracer):
        return None
    return HostCall(last.program, last.run, last.blank, last.leaves, plan, context, last.names, t0, tf, last.params,
                    last.ext, origin)


def _under_reverse_mode(leaves) -> bool:
    """Whether a value is being traced for reverse-mode differentiation: jax.grad and jax.vjp
    linearize (a LinearizeTracer; in older JAX a JVPTracer whose tangent is being staged)."""
    for leaf in leaves:
        seen = 0
        while isinstance(leaf, jax.core.Tracer) and seen < 8:
            name = type(leaf).__name__
            if name == "LinearizeTracer":
                return True
            if name == "JVPTracer" and type(getattr(leaf, "tangent", None)).__name__ == "JaxprTracer":
                return True
            leaf = getattr(leaf, "primal", getattr(leaf, "val", None))
            seen += 1
    return False


def _system_label(system) -> str:
    return f"{type(system).__name__} '{getattr(system, 'name', '')}'"


def _simulate(system, context, t_span, options, recorded_signals, tick_origin) -> SimulationResults:
    options = options or _DEFAULT_OPTIONS
    if not options.enable_tracing and not jax.config.jax_disable_jit:
        # The same program, run op by op without compiling (for debugging callbacks).
        with jax.disable_jit():
            return _simulate(system, context, t_span, options, recorded_signals, tick_origin)
    repeat = _reuse_last_host_call(system, context, t_span, options, recorded_signals, tick_origin)
    if repeat is not None:
        return _run_host(repeat)
    plan, t0, tf, states, params, ext = prepare_inputs(system, context, t_span)
    origin = None if tick_origin is None else _time_value(plan, tick_origin)
    names, ports = _resolve_recorded(plan, recorded_signals)
    flat = jax.tree_util.tree_flatten((states, params))
    traced = not all(type(leaf) in _CONCRETE for leaf in flat[0]) and any(
        isinstance(leaf, jax.core.Tracer) for leaf in flat[0])
    traced = traced or any(isinstance(t, jax.core.Tracer) for t in (t0, tf, origin)) or _is_traced(ext)
    if traced:
        if not options.reverse_mode and _under_reverse_mode(flat[0] + [t0, tf, origin]):
            raise OptionsError(
                f"simulate of {_system_label(system)} is being differentiated in reverse mode (jax.grad, jax.vjp, "
                "jax.jacrev or jax.linearize), which the default loop does not support: pass options=SimulatorOptions("
                "enable_autodiff=True) (optionally with max_major_steps=N to bound the loop). Forward mode "
                "(jax.jvp, jax.jacfwd) needs no option.")
        mode = "reverse" if options.reverse_mode else "forward"
    else:
        mode = "host"
    program = get_program(system, plan, states, params, options, ports, mode, flat)
    if traced:
        return _finish_traced(program, plan, context, names, t0, tf, states, params, ext, origin=origin)
    last = _host_cache(plan).last_call = _LastHostCall(plan, context, options, recorded_signals, names, ports,
                                                       states, params, ext, program, t_span, (t0, tf), origin)
    return _run_host(HostCall(program, last.run, last.blank, last.leaves, plan, context, names, t0, tf, params, ext,
                              origin))


def _run_host(call: HostCall) -> SimulationResults:
    """A host run of `call`: its first chunk, and the next ones while it runs on."""
    program = call.program
    out = call.run(call.t0, call.tf, call.origin, call.blank, *call.leaves)
    # `np.asarray` is a view of the CPU buffer (`jax.device_get` copies).
    host = np.asarray(out)
    layout = program.out
    status = layout.status(host)
    if status == Status.RUNNING:  # more than one chunk
        return _run_host_chunks(call, out, host)
    time = outputs = None
    if layout.n_buffers:
        time, rows = layout.buffers(host, layout.rows(host))
        # Writable copies (as NumPy users expect: `res.outputs["y"][0] = ...`), not
        # read-only views of the device buffer; a few hundred ns for a typical run.
        time = time.copy()
        outputs = dict(zip(call.names, [r.copy() for r in rows]))
    return _host_results(call, host, status, time, outputs)


def _run_host_chunks(call: HostCall, out, host):
    """A host run past its first chunk (`out`, `host`): the next chunks, until the run ends."""
    program, tf = call.program, call.tf
    limit = program.options.wall_time_limit
    deadline = None if limit is None else monotonic() + limit
    layout = program.out
    recording = program.loop.recording
    times, rows = [], []
    while True:
        status = layout.status(host)
        if recording:
            chunk_t, chunk_y = layout.buffers(host, layout.rows(host))
            times.append(chunk_t)
            rows.append(chunk_y)
        if status != Status.RUNNING:
            break
        if deadline is not None and monotonic() > deadline:
            t_now = float(program.pack.field(layout.packs(host), "t"))
            raise SimulationError(
                f"simulation stopped at t={t_now:.6g} of t_end={float(tf):.6g}: the wall-time limit of {limit:g} s "
                "was reached; shorten the run, loosen rtol/atol, or raise wall_time_limit"
            )
        out = call.run(call.t0, tf, call.origin, out, *call.leaves)
        host = np.asarray(out)
    time = outputs = None
    if recording:
        time = np.concatenate(times)
        outputs = {name: np.concatenate([r[j] for r in rows]) for j, name in enumerate(call.names)}
    return _host_results(call, host, status, time, outputs)


def _host_results(call: HostCall, host, status, time, outputs):
    program, plan, tf, params = call.program, call.plan, call.tf, call.params
    layout = program.out
    if status not in (Status.DONE, Status.TERMINAL):
        _raise_for_status(program, plan, status, program.pack.unpack(layout.packs(host), (None, None, None, ())),
                          float(tf), layout.final_states(host), params, call.ext)
    final_context = None
    if program.options.return_context:
        # A finished run lands exactly on tf (the last step is cut to end there); only a
        # terminal event stops it earlier, and then the pack has the time.
        t_end = tf if status == Status.DONE else program.pack.field(layout.packs(host), "t")
        final_context = context_from_arrays(plan, call.context, t_end, layout.final_states(host), params)
    # Positional: a NamedTuple built from keywords costs more, on every call.
    return SimulationResults(final_context, time, outputs, None, _LazyStats(plan, layout, host),
                             None if time is None else len(time))


class _LazyStats:
    """`SimulationStats`, built from the host's counters only when asked for."""

    def __init__(self, plan, layout: HostOutput, host: np.ndarray):
        self._plan, self._layout, self._host, self._value = plan, layout, host, None

    def _get(self) -> SimulationStats:
        if self._value is None:
            plan, packs = self._plan, self._layout.packs(self._host)
            acc, rej, major, counts = (self._layout.pack.field(packs, name)
                                       for name in ("n_accepted", "n_rejected", "n_major", "event_counts"))
            self._value = SimulationStats(
                accepted_steps=int(acc), rejected_steps=int(rej), major_steps=int(major),
                events=int(np.sum(counts)),
                event_counts={f"{plan.paths[z.leaf]}.{z.label}": int(counts[k])
                              for k, z in enumerate(plan.zero_crossings)},
            )
        return self._value

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._get(), name)

    def __eq__(self, other):
        return self._get() == other

    def __repr__(self) -> str:
        return repr(self._get())


def _finish_traced(program: Program, plan, context, names, t0, tf, states, params, ext,
                   raise_errors: bool = True, origin=None) -> SimulationResults:
    carry = program.run_traced(t0, tf, states, params, ext, origin)
    if raise_errors:
        carry = _error_if_failed(program, carry)
    loop = program.loop
    final_states = loop.join(carry.xc, carry.rest)
    time = outputs = None
    if loop.recording:
        valid = jnp.arange(loop.B) < carry.idx
        last = jnp.maximum(carry.idx - 1, 0)

        def pad(buf):
            buf = buf[: loop.B]
            mask = valid.reshape((-1,) + (1,) * (buf.ndim - 1))
            return jnp.where(mask, buf, buf[last])

        time = pad(carry.buf_t)
        outputs = {name: pad(b) for name, b in zip(names, carry.buf_y)}
    final = context_from_arrays(plan, context, carry.t, final_states, params)
    return SimulationResults(context=final, time=time, outputs=outputs, parameters=None, stats=None,
                             num_samples=carry.idx if loop.recording else None)


_TRACED_MESSAGES = {
    Status.MAX_STEPS: "the step budget ran out before the end time; raise SimulatorOptions(max_steps=...)",
    Status.MAX_MAJOR: "max_major_steps ran out before the end time; raise SimulatorOptions(max_major_steps=...)",
    Status.NONFINITE: "the state became non-finite (NaN or inf); run simulate outside jit to see which block",
    Status.STEP_TOO_SMALL: "the step size underflowed; the model may be stiff (use ode_solver_method='bdf')",
    Status.ZENO: "events accumulate in time (Zeno behaviour): the model chatters; run outside jit for details",
    Status.BUFFER_FULL: "the recording buffer is full; raise SimulatorOptions(buffer_length=...)",
}


def _error_if_failed(program: Program, carry):
    import equinox as eqx

    failed = (carry.status != Status.DONE) & (carry.status != Status.TERMINAL)
    codes = sorted(_TRACED_MESSAGES)
    index = jnp.argmax(jnp.asarray(codes) == carry.status)
    # Attach the check to everything the caller may use, so dead-code elimination keeps it.
    guarded = (carry.t, carry.xc, carry.rest, carry.buf_t, carry.buf_y)
    t, xc, rest, buf_t, buf_y = eqx.branched_error_if(
        guarded, failed, index, [f"jaxonomy.simulate: {_TRACED_MESSAGES[c]}" for c in codes])
    return carry._replace(t=t, xc=xc, rest=rest, buf_t=buf_t, buf_y=buf_y)


def _nonfinite_blocks(program: Program, plan, carry, params, ext, t_end: float) -> list[str]:
    """Blocks whose state or derivative is non-finite somewhere in the failed step."""
    loop = program.loop
    xc = np.asarray(carry.xc)
    bad = []
    f0 = np.asarray(loop.rhs(params, ext, carry.rest)(carry.t, carry.xc))
    for t_probe in np.linspace(float(carry.t), t_end, 9):
        for x in (xc, xc + (t_probe - float(carry.t)) * f0):
            states = loop.join(jnp.asarray(x), carry.rest)
            derivs = plan.derivatives(jnp.asarray(t_probe), states, params, ext)
            for i, leaf in enumerate(plan.leaves):
                values = jax.tree_util.tree_leaves((states[i].continuous_state, states[i].discrete_state, derivs[i]))
                label = f"{type(leaf).__name__} '{plan.paths[i]}'"
                if label not in bad and any(not np.all(np.isfinite(np.asarray(a))) for a in values
                                            if np.asarray(a).dtype.kind == "f"):
                    bad.append(label)
        if bad:
            break
    return bad


def _raise_for_status(program: Program, plan, status, carry, tf, final_states, params, ext) -> None:
    t = float(carry.t)
    opts = program.loop.options
    if status in (Status.DONE, Status.TERMINAL):
        return
    if status == Status.MAX_STEPS:
        raise StepBudgetExceededError(
            f"simulation stopped at t={t:.6g} before the end time t_end={tf:.6g}: the budget of max_steps={program.loop.max_steps} "
            f"solver steps ran out ({int(carry.n_accepted)} accepted, {int(carry.n_rejected)} rejected); "
            "raise SimulatorOptions(max_steps=...), or loosen rtol/atol"
        )
    if status == Status.MAX_MAJOR:
        raise StepBudgetExceededError(
            f"simulation stopped at t={t:.6g} before the end time t_end={tf:.6g}: max_major_steps={opts.max_major_steps} "
            "major steps (discrete updates and events) were used up; raise SimulatorOptions(max_major_steps=...)"
        )
    if status == Status.NONFINITE:
        t_end = min(tf, t + 4 * float(carry.h))  # the failed attempt was 4x the step now proposed
        blocks = _nonfinite_blocks(program, plan, carry, params, ext, t_end)
        where = f" in {', '.join(blocks)}" if blocks else ""
        raise SimulationError(
            f"the state became non-finite (NaN or inf) in the step from t={t:.6g} to t={t_end:.6g}{where}; "
            "check the model's equations and parameters near that time"
        )
    if status == Status.STEP_TOO_SMALL:
        raise SimulationError(
            f"the step size underflowed at t={t:.6g}: the solver cannot make progress. The model may be stiff "
            "(use ode_solver_method='bdf') or have a discontinuity that is not declared as an event"
        )
    if status == Status.ZENO:
        counts = np.asarray(carry.event_counts)
        z = plan.zero_crossings[int(np.argmax(counts))]
        raise ZenoError(
            f"Zeno behaviour at t={t:.9g}: event '{z.label}' of {type(plan.leaves[z.leaf]).__name__} "
            f"'{plan.paths[z.leaf]}' fired {opts.zeno_event_limit} times in a row at almost the same time "
            "(the model chatters); add a terminal condition, hysteresis, or stop the run before this time"
        )
    if status == Status.BUFFER_FULL:  # pragma: no cover - host mode drains chunks
        raise BufferFullError("the recording buffer is full; raise SimulatorOptions(buffer_length=...)")
    raise SimulationError(f"simulation ended with unexpected status {status}")  # pragma: no cover


def compile_count(system) -> int:
    """How many times programs cached on `system` were traced (each trace is a compilation)."""
    return sum(p.trace_count for p in system._plan_cache.values() if isinstance(p, Program))
