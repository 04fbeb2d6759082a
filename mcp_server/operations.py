"""The heavy operations of the tools (everything that compiles or simulates), as plain functions.

CONTRACT (for the worker pool, `heavy(ctx, fn, *args)` in tools/_common.py):
- each `*_op(spec: dict, request: dict) -> dict` takes only picklable plain data (the model spec as
  JSON-able dict, the request as a dict of Python scalars, lists, and NumPy arrays) and returns only
  NumPy arrays, Python scalars, lists and dicts: no session objects, no JAX arrays, no closures;
- the request carries the limits it needs (`max_steps`, `wall_time_s`, `max_signals`, `max_compiled`, ...);
- compiled models are cached per process (`MODELS`, keyed by the spec's structure), so a worker
  process that runs the ops keeps its compiled programs between calls; the session-side bookkeeping
  (storing runs for get_signal, applying fitted values) stays in the tools;
- failures raise `ToolError` (its message is what the client reads) or a `JaxonomyError`, both plain
  picklable exceptions whose first line says what to do.
`compilations()` counts CompiledModels made in this process (each a new structure).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from jaxonomy.models.engine import StepBudgetExceededError
from jaxonomy.models.runtime import CompiledModel, ModelCache, default_max_step, signal_component, signal_values
from jaxonomy.models.spec import ModelSpec

from .budgets import check_compile_memory, check_elements_needed, simulation_samples
from .errors import ToolError

__all__ = ["MODELS", "simulate_op", "sweep_op", "fit_op", "linearize_op", "compilations", "model_for"]

MODELS = ModelCache(size=64)


def compilations() -> dict:
    """{'structures': CompiledModels built, 'cached': how many are kept, 'programs': programs the kept ones
    traced (the engine's compile counter)} in this process."""
    return {"structures": MODELS.builds, "cached": len(MODELS),
            "programs": sum(m.compile_count() for m in MODELS.models())}


def model_for(spec: dict | ModelSpec, keep: int | None = None) -> tuple[CompiledModel, Any, ModelSpec, bool]:
    """The compiled model of `spec`'s structure, a context with its values, the parsed spec, and whether the
    model was cached already; `keep` (the request's `max_compiled`) bounds the structures this process keeps."""
    parsed = spec if isinstance(spec, ModelSpec) else ModelSpec.model_validate(spec)
    if keep:
        MODELS.size = int(keep)
    model, reused = MODELS.get(parsed)
    return model, model.context_for(parsed), parsed, reused


def options_for(spec: ModelSpec, request: dict, stop_time: float | None = None, **extra: Any):
    """SimulatorOptions of a request: solver, tolerances, step budget, wall-time limit, max step.

    The options are part of a compiled program's key, so they must not follow the stop time closely. The
    largest step (which sets how densely a run is sampled) is a power of two near the *model's*
    stop_time / 400 for every run from 1/16 to 64 times the model's stop_time (25 to some 50,000
    samples), and 1024 times that step in each further window 1024 times longer (or shorter): one
    program per window of stop times 1024 wide."""
    import jaxonomy as jx

    method = request.get("solver") or spec.solver.method
    options = dict(ode_solver_method=method, rtol=spec.solver.rtol, atol=spec.solver.atol,
                   max_steps=int(request.get("max_steps", 200_000)))
    if request.get("wall_time_s"):
        options["wall_time_limit"] = float(request["wall_time_s"])
    if spec.solver.max_step is not None:
        options["max_minor_step_size"] = spec.solver.max_step
    elif stop_time is not None:
        window = math.floor(math.log(16.0 * stop_time / spec.stop_time, 1024.0))
        options["max_minor_step_size"] = default_max_step(spec.stop_time) * 1024.0**window
    options.update(extra)
    return jx.SimulatorOptions(**options)


def _check_stop_time(stop_time: float, request: dict) -> None:
    if not stop_time > 0 or not math.isfinite(stop_time):
        raise ToolError(f"stop_time must be a positive, finite number of seconds, got {stop_time}; give e.g. 10")
    limit = float(request.get("max_stop_time", math.inf))
    if stop_time > limit:
        raise ToolError(f"stop_time={stop_time:g} is above the server's limit of {limit:g} s; simulate a "
                        "shorter horizon")


def _signals(model: CompiledModel, refs: list[str] | None, limit: int) -> list[str]:
    names = model.expand(list(refs)) if refs else model.signal_names()[:limit]
    if len(names) > limit:
        raise ToolError(f"{len(names)} signals requested; the limit is {limit}. Pick the signals you need")
    if not names:
        raise ToolError("the model has no block outputs to record; add a block with an output (a source, an "
                        "integrator, ...)")
    return names


def _record(model: CompiledModel, names: list[str], limit: int | None = None) -> dict:
    """The ports to record for `names` (a component 'block.port[i]' records its port). With a `limit`, every
    block output when there are at most `limit`: the recorded ports are part of the program's key, so
    asking for other signals of the same model then reuses the program."""
    every = model.signal_names()
    if limit is not None and len(every) <= limit:
        return model.ports(every)
    return model.ports(list(dict.fromkeys(signal_component(n)[0] for n in names)))


def _select(outputs: dict, names: list[str], axis: int = 0) -> dict:
    """{name: samples} for each requested name: a port as recorded, or one component of it."""
    out = {}
    for name in names:
        base, index = signal_component(name)
        values = outputs[base]
        out[name] = values if not index else (signal_values(values, index) if axis == 0 else
                                               np.stack([signal_values(v, index) for v in values]))
    return out


def _check_run_memory(model: CompiledModel, context, ports: dict, stop_time: float, options, request: dict,
                      members: int = 1, samples: int | None = None) -> None:
    """Refuse a run whose recording or solver state would exceed the call's element budget, or whose program
    would need more than the compile budget to compile, before it is compiled (mcp_server/budgets.py)."""
    per_sample = model.sample_elements(ports)  # sized once per structure and set of ports
    if samples is None:
        samples = simulation_samples(stop_time, options.max_minor_step_size, int(request.get("max_steps", 200_000)))
    who = f"{members} members x " if members > 1 else ""
    check_elements_needed(f"recording {len(ports)} port(s) of {per_sample:,} values at {who}{samples:,} samples",
                          float(members) * per_sample * samples,
                          "Record fewer or smaller signals (signals=[...]), shorten stop_time, use fewer sweep "
                          "values, or give the model a larger solver max_step")
    n = model.state_elements(context)
    if str(options.ode_solver_method).lower() == "bdf":
        check_elements_needed(f"the implicit solver's Jacobian of {n:,} states", float(members) * n * n * 2,
                              "Use fewer states or an explicit solver (solver='dopri5')")
    check_elements_needed(f"the solver state of {who}{n:,} states", float(members) * n * 16,
                          "Use fewer states or fewer sweep values")
    check_compile_memory(model, context, ports, options)  # traced once per structure, solver and ports


def _budget_error(exc: Exception, request: dict) -> ToolError:
    return ToolError(f"the simulation needed more than the server's {request.get('max_steps')} solver steps "
                     f"({str(exc).split(':')[0]}); shorten stop_time, loosen rtol/atol, or use solver='bdf' if "
                     "the model is stiff")


EVENT_LOG_ENTRIES = 64


def _event_times(counts: dict, logged: Any) -> dict[str, list[float]]:
    """{'block.event': its first MAX_TIMES times} for the events that fired; the engine's log is keyed by
    the index of the event in the plan's list, the order of `stats.event_counts`."""
    from .summaries import MAX_TIMES

    names = list(counts)
    if not logged or any(not 0 <= int(k) < len(names) for k in logged):
        return {}
    return {names[int(k)]: [float(t) for t in np.asarray(times)[:MAX_TIMES]] for k, times in logged.items()
            if len(times)}


def simulate_op(spec: dict, request: dict) -> dict:
    """request: stop_time, signals (None: every output up to max_signals), solver, max_steps, wall_time_s,
    max_signals, max_stop_time. Returns time, outputs {name: (T, ...)}, steps, rejected_steps,
    event_counts, event_times (the first `MAX_TIMES` times of each event that fired, by 'block.event'),
    wall_time_s, recompiled, structure_cached."""
    start = time.perf_counter()
    model, context, parsed, reused = model_for(spec, request.get("max_compiled"))
    stop_time = float(request.get("stop_time") or parsed.stop_time)
    _check_stop_time(stop_time, request)
    if not reused:
        model.check_inputs_connected()
    limit = int(request.get("max_signals", 24))
    names = _signals(model, request.get("signals"), limit)
    # The engine's event log (64 entries, the size that keeps the loop as fast as without: event_log.py)
    # gives each zero-crossing event's times; a model without such events carries no log.
    options = options_for(parsed, request, stop_time, record_event_times=True, max_event_times=EVENT_LOG_ENTRIES)
    ports = _record(model, names, limit)
    # Counted from before the estimate: it traces the program that the run then reuses.
    traced_before = model.compile_count()
    _check_run_memory(model, context, ports, stop_time, options, request)
    try:
        run = model.simulate(context, stop_time, ports, options)
    except StepBudgetExceededError as exc:
        raise _budget_error(exc, request) from None
    stats = run.stats
    return {
        "time": run.time, "outputs": _select(run.outputs, names), "stop_time": stop_time,
        "steps": int(stats.accepted_steps), "rejected_steps": int(stats.rejected_steps),
        "event_counts": {str(k): int(v) for k, v in stats.event_counts.items() if v},
        "event_times": _event_times(stats.event_counts, run.event_times),
        "wall_time_s": time.perf_counter() - start, "recompiled": model.compile_count() > traced_before, "structure_cached": reused,
    }


def sweep_op(spec: dict, request: dict) -> dict:
    """request: parameter, values (list), signals, stop_time, solver, max_steps, wall_time_s, max_signals.
    Returns time, outputs {name: (N, T, ...)}, wall_time_s."""
    from jaxonomy.models.engine import SimulationError

    start = time.perf_counter()
    model, context, parsed, _ = model_for(spec, request.get("max_compiled"))
    stop_time = float(request.get("stop_time") or parsed.stop_time)
    _check_stop_time(stop_time, request)
    limit = int(request.get("max_signals", 24))
    names = _signals(model, request.get("signals"), limit)
    options = options_for(parsed, request, stop_time)
    ports = _record(model, names, limit)
    members = max(8, 1 << (len(request["values"]) - 1).bit_length()) if request["values"] else 1  # padded batch
    _check_run_memory(model, context, ports, stop_time, options, request, members=members, samples=401)
    try:
        t, outputs = model.sweep(context, request["parameter"], request["values"], stop_time, ports, options)
        outputs = _select(outputs, names, axis=1)
    except SimulationError as exc:
        raise ToolError(f"{str(exc).split('; adjust')[0]}; narrow the range of values, shorten stop_time, or "
                        "loosen rtol/atol") from None
    return {"time": t, "outputs": outputs, "wall_time_s": time.perf_counter() - start}


def fit_op(spec: dict, request: dict, on_evaluation=None) -> dict:
    """request: parameters, time (array), data {name: array}, bounds, max_iterations, method, max_steps,
    wall_time_s. Returns the FitResult's fields as plain data."""
    from jaxonomy.optimization.fitting import fit_parameters

    model, context, parsed, _ = model_for(spec, request.get("max_compiled"))
    t = np.asarray(request["time"], dtype=float)
    data = {}
    for name, values in request["data"].items():
        base, index = signal_component(name)
        suffix = f"[{','.join(str(i) for i in index)}]" if index else ""
        model.canonical_output(base)  # raises naming the block's ports when there is no such port
        data[base + suffix] = np.asarray(values, dtype=float)
    stop = float(t[-1])
    options = options_for(parsed, {**request, "max_steps": min(int(request.get("max_steps", 50_000)), 50_000)},
                          stop, buffer_length=4096)
    wall = request.get("wall_time_s")
    result = fit_parameters(model.diagram, context, list(request["parameters"]), t, data,
                            bounds=request.get("bounds"), max_iterations=int(request.get("max_iterations", 200)),
                            method=request.get("method", "auto"), options=options, on_evaluation=on_evaluation,
                            deadline_s=None if wall is None else 0.8 * float(wall), cache=model.functions,
                            ports=_record(model, list(data)))
    return {
        "values": result.values, "initial": result.initial, "loss_initial": result.loss_initial,
        "loss_final": result.loss_final, "iterations": result.iterations, "simulations": result.simulations,
        "converged": result.converged, "wall_time_s": result.wall_time_s, "method": result.method,
        "predictions_initial": result.predictions_initial, "predictions_final": result.predictions_final,
    }


def linearize_op(spec: dict, request: dict) -> dict:
    """request: inputs, outputs, states {block: x}, input_values {'block.port': u}, time, bode (bool).
    Returns inputs, outputs, A, B, C, D (NumPy), eigenvalues (complex array), stable, dt, and the
    frequency response (omega, response) when bode."""
    model, context, parsed, _ = model_for(spec, request.get("max_compiled"))
    n = model.state_elements(context)
    m, p = len(request["inputs"]), len(request["outputs"])
    check_elements_needed(f"the Jacobian of {n:,} states, {m} inputs and {p} outputs", 3.0 * (n + m) * (n + p),
                          "Linearize a smaller model (fewer states)")
    ins, outs, lin = model.linearize(context, list(request["inputs"]), list(request["outputs"]),
                                     request.get("states") or {}, request.get("input_values") or {},
                                     float(request.get("time", 0.0)))
    out = {"inputs": ins, "outputs": outs, "A": np.asarray(lin.A, dtype=float), "B": np.asarray(lin.B, dtype=float),
           "C": np.asarray(lin.C, dtype=float), "D": np.asarray(lin.D, dtype=float),
           "eigenvalues": np.asarray(lin.eigenvalues()), "stable": bool(lin.is_stable()), "dt": lin.dt,
           "input_names": list(lin.input_names or ins), "output_names": list(lin.output_names or outs)}
    if request.get("bode") and lin.A.size + lin.D.size:
        from jaxonomy.analysis import frequency_response

        fr = frequency_response(lin)
        out["omega"], out["response"] = np.asarray(fr.omega), np.asarray(fr.response)
    return out


def signal_of(outputs: dict, name: str) -> tuple[str, np.ndarray]:
    """(base name, samples) of 'block.port' or 'block.port[i]' in recorded `outputs`."""
    base, index = signal_component(name)
    if base not in outputs:
        raise KeyError(base)
    return base, signal_values(outputs[base], index)
