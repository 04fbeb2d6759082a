"""`simulate` and `simulate_segment`: a thin host function over programs compiled once per structure.

Two ways to run:
- host mode (no tracers in the inputs): a compiled chunk runs the loop until
  its recording buffer is full or the run ends; the host concatenates chunks,
  so nothing is ever dropped, and raises clear errors on failure
  (`host_run.py`, `failures.py`);
- traced mode (inside the user's `jit`, `grad`, `vmap`): one fixed-size
  program, a nested checkpointed loop for reverse mode; failures raise through
  `equinox.error_if` (`_finish_traced` here).

The pieces live beside this module: `program.py` (`Program`, compiled and
cached per structure, never per value), `host_inputs.py` (`prepare_inputs`,
the conversions and the `HostCache` kept on the plan), `host_run.py` (the
chunked host run and its results), `failures.py` (a status as an error). The
names they held when they lived here are importable from here still.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..framework.allocation import program_equations
from ..framework.errors import OptionsError
from ..framework.plan import context_from_arrays
from .errors import remap_errors
from .event_log import traced_event_times
from .failures import _error_if_failed
from .host_inputs import (  # noqa: F401  (HostCache: re-exported, named by framework/plan.py)
    _CONCRETE,
    HostCache,
    _host_cache,
    _resolve_recorded,
    _time_value,
    prepare_inputs,
)
from .host_run import HostCall, _LastHostCall, _reuse_last_host_call, _run_host
from .options import SimulatorOptions
from .program import Program, compile_count, get_program
from .results import ResultsOptions, SimulationResults

__all__ = ["simulate", "simulate_segment", "host_program_size", "Program", "compile_count", "get_program",
           "prepare_inputs"]

_DEFAULT_OPTIONS = SimulatorOptions()


def _is_traced(tree) -> bool:
    if isinstance(tree, tuple) and all(v is None for v in tree):  # no external inputs: the usual case
        return False
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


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
    (`diff_mode="forward"`) and `jax.vmap`. A block that declared an initial-state
    function (`LeafSystem.declare_initial_state`, e.g. an acausal block whose consistent
    initial state depends on its parameters) starts from the state it solves at t0 for the
    context's parameter values (`simulate_segment`: in the first segment only).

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


def host_program_size(system, context, t_span, options: SimulatorOptions | None = None,
                      recorded_signals: dict | None = None) -> int:
    """Equations (sub-programs included) of the program a plain `simulate(system, context, t_span, options,
    recorded_signals)` compiles, for a compile-memory estimate before compiling it. The program is traced
    from shapes through JAX's own tracing of that program, so the `simulate` that follows reuses the trace
    (it then only lowers and compiles). 0 when `options` run without compiling (`enable_tracing=False`)."""
    options = options or _DEFAULT_OPTIONS
    if not options.enable_tracing:
        return 0
    plan, t0, tf, states, params, ext = prepare_inputs(system, context, t_span)
    _, ports = _resolve_recorded(plan, recorded_signals)
    flat = jax.tree_util.tree_flatten((states, params))
    program = get_program(system, plan, states, params, options, ports, "host", flat)
    leaves, tree = jax.tree_util.tree_flatten((states, params, ext))
    run, blank = program.host_entry(tree, t0, tf, None, leaves)
    return program_equations(run.trace(t0, tf, None, blank, *leaves).jaxpr.jaxpr)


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
    event_times = traced_event_times(carry.log_t, carry.log_z, carry.event_counts) if loop.log_capacity else None
    return SimulationResults(context=final, time=time, outputs=outputs, parameters=None, stats=None,
                             num_samples=carry.idx if loop.recording else None, event_times=event_times)
