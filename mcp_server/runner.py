"""Heavy work off the event loop, and simulations that compile once per structure.

- `Workers.run(fn, ...)` runs `fn` in a worker thread behind one server-wide
  `anyio.CapacityLimiter`, under the wall-time limit.
- `prepare(session, spec, signals)` returns a diagram and a context for a spec.
  Diagrams are cached per session under the spec's *structure* (the spec
  with dynamic parameter values replaced by their shapes): a new parameter
  value reuses the cached diagram and its compiled programs, the values
  entering through the context.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from typing import Any, Callable

import anyio
import numpy as np

from jaxonomy.framework.context import DiagramContext, LeafContext, as_parameter_value
from jaxonomy.framework.diagram import Diagram
from jaxonomy.framework.errors import JaxonomyError, StepBudgetExceededError
from jaxonomy.framework.ports import OutputPort
from jaxonomy.models.build import build_diagram, find_output_port
from jaxonomy.models.spec import ModelSpec, SubsystemSpec

from .errors import ToolError
from .limits import Limits

__all__ = ["Workers", "Prepared", "prepare", "structure_key", "simulator_options", "default_signals",
           "run_simulation", "SimulationOutcome"]

log = logging.getLogger("jaxonomy.mcp")


class Workers:
    """A bounded pool for compile/simulate/fit work, shared by every session of a server."""

    def __init__(self, limits: Limits):
        self.limits = limits
        self._limiter: anyio.CapacityLimiter | None = None

    @property
    def limiter(self) -> anyio.CapacityLimiter:
        if self._limiter is None:  # created inside the event loop that uses it
            self._limiter = anyio.CapacityLimiter(self.limits.worker_threads)
        return self._limiter

    async def run(self, fn: Callable[..., Any], *args: Any, what: str = "simulation") -> Any:
        wall = self.limits.max_wall_time_s
        try:
            with anyio.fail_after(wall):
                return await anyio.to_thread.run_sync(_guarded, fn, args, limiter=self.limiter,
                                                      abandon_on_cancel=True)
        except TimeoutError:
            raise ToolError(
                f"the {what} did not finish within the server's wall-time limit of {wall:g} s; shorten stop_time, "
                "loosen rtol/atol, or simplify the model (the limit is JAXONOMY_MCP_MAX_WALL_TIME_S)"
            ) from None


def _guarded(fn: Callable[..., Any], args: tuple) -> Any:
    """Run `fn` and turn unexpected failures into a ToolError the model can read."""
    try:
        return fn(*args)
    except (ToolError, JaxonomyError):
        raise
    except Exception as exc:  # noqa: BLE001 - JAX/XLA errors of a user's model are reported, not crashes
        log.exception("worker failed")
        text = str(exc).strip().splitlines()[0][:400] if str(exc).strip() else ""
        raise ToolError(f"the computation failed ({type(exc).__name__}: {text}); run validate_model to find the "
                        "block at fault, then fix its parameters or connections") from exc


# -- structure keys ----------------------------------------------------------------
def _resolve_refs(value: Any, params: dict) -> Any:
    if isinstance(value, str) and value in params:
        return params[value]
    if isinstance(value, list):
        return [_resolve_refs(v, params) for v in value]
    if isinstance(value, dict):
        return {k: _resolve_refs(v, params) for k, v in value.items()}
    return value


def _shape(value: Any) -> list:
    arr = np.asarray(value)
    return ["dynamic", list(arr.shape), str(arr.dtype)]


def structure_key(spec: ModelSpec, diagram: Diagram) -> str:
    """What compiled programs depend on: the spec with dynamic parameter values replaced by shapes."""
    leaves = diagram.leaf_paths()
    params = dict(spec.parameters)

    def scope(s: SubsystemSpec, prefix: str) -> dict:
        blocks = []
        for b in s.blocks:
            dynamic = leaves[prefix + b.name]._dynamic_parameters
            out = {}
            for k, v in b.parameters.items():
                if k in dynamic:
                    out[k] = _shape(dynamic[k])
                elif isinstance(v, dict) and v and all(kk in dynamic for kk in v):
                    out[k] = {kk: _shape(dynamic[kk]) for kk in v}
                else:
                    out[k] = _resolve_refs(v, params)
            blocks.append([b.type, b.name, out])
        return {
            "blocks": blocks,
            "subsystems": [[x.name, scope(x, f"{prefix}{x.name}.")] for x in s.subsystems],
            "connections": sorted([c.source, c.target] for c in s.connections),
            "inputs": [[e.name, e.port] for e in s.inputs],
            "outputs": [[e.name, e.port] for e in s.outputs],
        }

    return json.dumps(scope(spec, ""), sort_keys=True, default=str)


@dataclasses.dataclass
class _Cached:
    diagram: Diagram
    context: Any
    functions: dict = dataclasses.field(default_factory=dict)  # jitted helpers (fit losses) for this structure


@dataclasses.dataclass
class Prepared:
    diagram: Diagram
    context: Any
    signals: dict[str, OutputPort]
    reused: bool
    functions: dict


def _context_with_values(cached: _Cached, fresh: Diagram) -> Any:
    """The cached diagram's context holding the fresh diagram's parameter values and initial states."""
    fresh_leaves = fresh.leaf_paths()
    base = cached.context
    subs = dict(base.subcontexts)
    for path, leaf in cached.diagram.leaf_paths().items():
        new = fresh_leaves[path]
        sub = subs[leaf.system_id]
        params = {k: as_parameter_value(k, sub.parameters.get(k), v) for k, v in new._dynamic_parameters.items()}
        state = sub.state
        default = new.default_state()
        if default.continuous_state is not None:
            state = state.with_continuous_state(default.continuous_state)
        if default.discrete_state is not None and not callable(new._discrete_default):
            state = state.with_discrete_state(default.discrete_state)
        if default.mode is not None:
            state = state.with_mode(default.mode)
        subs[leaf.system_id] = LeafContext(leaf, sub.time, state, params)
    return DiagramContext(cached.diagram, base.time, subs)


def prepare(session, spec: ModelSpec, signals: list[str] | None, check_inputs: bool = True) -> Prepared:
    """Diagram, context and recorded ports for `spec`, reusing a compiled diagram of the same structure."""
    fresh = build_diagram(spec)
    key = structure_key(spec, fresh)
    cached = session.compiled_get(key)
    reused = cached is not None
    if cached is None:
        cached = _Cached(fresh, fresh.create_context())
        session.compiled_put(key, cached)
    # Always rebuilt the same way, so the context's dtypes (and jit caches keyed on them) never change.
    context = _context_with_values(cached, fresh)
    if not reused and check_inputs:
        check_inputs_connected(fresh)
    refs = expand_signals(cached.diagram, signals) if signals else default_signals(cached.diagram,
                                                                                   session.limits.max_signals)
    if len(refs) > session.limits.max_signals:
        raise ToolError(f"{len(refs)} signals requested; the limit is {session.limits.max_signals}. Pick the "
                        "signals you need")
    ports = {ref: find_output_port(cached.diagram, ref) for ref in refs}
    return Prepared(cached.diagram, context, ports, reused, cached.functions)


def check_inputs_connected(diagram: Diagram) -> None:
    """Raise a ToolError naming the first block input nothing drives (before any compilation)."""
    from jaxonomy.framework.plan import get_plan

    plan = get_plan(diagram)
    for i, sources in enumerate(plan.sources):
        for k, src in enumerate(sources):
            if src.kind == "unconnected" or (src.kind == "external" and plan.fixed_external_inputs()[src.port]
                                             is None):
                leaf = plan.leaves[i]
                raise ToolError(
                    f"input '{plan.paths[i]}.{leaf.input_ports[k].name}' of {type(leaf).__name__} is not connected; "
                    f"connect(model_id, '<block>.out_0', '{plan.paths[i]}.{leaf.input_ports[k].name}') first "
                    "(validate_model lists every problem)"
                )


def expand_signals(diagram: Diagram, refs: list[str]) -> list[str]:
    """Signal references with 'block.*' expanded to every output of the block."""
    from jaxonomy.models.build import find_system

    out: list[str] = []
    for ref in refs:
        if ref.endswith(".*"):
            system = find_system(diagram, ref[:-2])
            out += [f"{ref[:-2]}.{p.name}" for p in system.output_ports]
        else:
            out.append(ref)
    return list(dict.fromkeys(out))


def default_signals(diagram: Diagram, limit: int) -> list[str]:
    """Every block output, in block order, up to `limit`."""
    refs = [f"{path}.{port.name}" for path, leaf in diagram.leaf_paths().items() for port in leaf.output_ports]
    return refs[:limit]


def default_max_step(stop_time: float) -> float:
    """A power of two near stop_time / 400: enough samples for faithful summaries and plots, and the same
    value (so the same compiled program) for every stop time within a factor of two."""
    return 2.0 ** math.floor(math.log2(stop_time / 400.0))


def simulator_options(spec: ModelSpec, limits: Limits, solver: str | None = None, stop_time: float | None = None,
                      **extra: Any):
    import jaxonomy as jx

    method = solver or spec.solver.method
    # The wall-time limit also stops the engine itself at its next chunk boundary, so a
    # call abandoned by the server does not keep a worker thread busy.
    options = dict(ode_solver_method=method, rtol=spec.solver.rtol, atol=spec.solver.atol, max_steps=limits.max_steps,
                   wall_time_limit=limits.max_wall_time_s)
    if spec.solver.max_step is not None:
        options["max_minor_step_size"] = spec.solver.max_step
    elif stop_time is not None:
        options["max_minor_step_size"] = default_max_step(stop_time)
    options.update(extra)
    return jx.SimulatorOptions(**options)


@dataclasses.dataclass
class SimulationOutcome:
    time: np.ndarray
    outputs: dict[str, np.ndarray]
    stats: Any
    wall_time_s: float
    compiled: bool  # a new program was compiled for this call


def check_stop_time(stop_time: float, limits: Limits) -> None:
    if not stop_time > 0:
        raise ToolError(f"stop_time must be positive, got {stop_time}")
    if stop_time > limits.max_stop_time:
        raise ToolError(f"stop_time={stop_time:g} is above the server's limit of {limits.max_stop_time:g} s; "
                        "simulate a shorter horizon")


def run_simulation(session, spec: ModelSpec, stop_time: float, signals: list[str] | None,
                   solver: str | None = None) -> SimulationOutcome:
    """Simulate `spec` from 0 to `stop_time` (in a worker thread)."""
    import jaxonomy as jx

    limits = session.limits
    check_stop_time(stop_time, limits)
    start = time.perf_counter()
    prepared = prepare(session, spec, signals)
    if not prepared.signals:
        raise ToolError("the model has no block outputs to record; add a block with an output (a source, an "
                        "integrator, ...)")
    options = simulator_options(spec, limits, solver, stop_time=stop_time)
    programs = len(prepared.diagram._plan_cache)  # compiled programs live there, one entry each
    try:
        results = jx.simulate(prepared.diagram, prepared.context, (0.0, float(stop_time)), options,
                              recorded_signals=prepared.signals)
    except StepBudgetExceededError as exc:
        raise ToolError(
            f"the simulation needed more than the server's {limits.max_steps} solver steps "
            f"({str(exc).split(':')[0]}); shorten "
            "stop_time, loosen rtol/atol, or use solver='bdf' if the model is stiff"
        ) from None
    outputs = {k: np.asarray(v) for k, v in results.outputs.items()}
    compiled = len(prepared.diagram._plan_cache) > programs
    return SimulationOutcome(np.asarray(results.time), outputs, results.stats, time.perf_counter() - start,
                             compiled)
