"""Memory estimates of a run, made before it starts and refused above the session's budget.

Blocks refuse their own parameter-sized arrays (`jaxonomy.framework.allocation`); what grows with
the *request* is estimated here, from shapes only (`CompiledModel.sample_elements` and
`state_elements` in jaxonomy/models/runtime.py: `jax.eval_shape`, nothing is computed, once per
structure and set of recorded ports):

- a simulation records every accepted step of each recorded port: elements per sample x samples,
  where samples is at least stop_time / max step (each step is at most that long) and at most the
  step budget;
- a sweep records members x grid points x elements per sample, and integrates members x state;
- a linearization makes the Jacobian of (states + inputs) by (states + outputs);
- an implicit solver (BDF) factorises a state x state Jacobian.

The budget is the call's `element_budget` (the session's memory budget in float64 elements,
set by `JaxonomyServer.call_tool` and in each worker process). Above it the call is refused with
the numbers and what to change; the worker's resident-memory cap stays as the last line behind
these estimates (mcp_server/execution.py).

Compile memory: before a simulation or sweep program is compiled, the whole program is traced
(`jax.make_jaxpr` of `jaxonomy.simulate`, shapes only, about 0.3-1 s once per structure, solver and
set of recorded ports) and its equations counted, sub-programs included. XLA's peak resident
memory while compiling it, measured on 2 shared cores for ExpressionODEs (4-24 states x 60 terms,
50-200 states x 3 terms), chains of 20-100 Gain + Integrator blocks and MLPs, stayed under
`MB_PER_EQUATION` (0.125 MB) per equation (docs/security.md has the table); a program whose
estimate exceeds `compile_budget_mb` (the server's `max_compile_memory_mb`) is refused before
compiling.
"""

from __future__ import annotations

import contextvars
import math
import weakref

from jaxonomy.models.engine import element_budget

from .errors import ToolError

__all__ = ["MB_PER_EQUATION", "check_compile_memory", "check_elements_needed", "compile_budget_mb", "program_size",
           "simulation_samples"]

MB_PER_EQUATION = 0.125  # compile-time resident memory per traced equation, the largest ratio measured
# MB XLA may use to compile one program; None (plain Python use): not checked. Set by the server
# (mcp_server.execution.allocation_budget) and in each worker process.
compile_budget_mb: contextvars.ContextVar[float | None] = contextvars.ContextVar("jaxonomy_compile_budget_mb",
                                                                                 default=None)


def simulation_samples(stop_time: float, max_step: float | None, max_steps: int) -> int:
    """Samples a run records at least: one per step, each step at most `max_step` long, capped by the step
    budget (the run stops there)."""
    if not max_step or max_step <= 0:
        return 1
    return int(min(float(max_steps), math.ceil(stop_time / max_step))) + 1


def check_elements_needed(what: str, elements: float, advice: str) -> None:
    """Raise `ToolError` when `elements` (float64 values) exceed the call's budget."""
    limit = element_budget.get()
    if elements > limit:
        raise ToolError(f"{what} needs about {elements:,.0f} array elements ({elements * 8 / 2**20:,.0f} MB); the "
                        f"limit here is {limit:,} ({limit * 8 / 2**20:,.0f} MB). {advice}")


_SIZES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # {model: {(solver, ports): equations}}


def _equations(jaxpr) -> int:
    """Equations of `jaxpr`, those of every sub-program (cond branches, loop bodies, inner jits) included."""
    total = 0
    for eqn in jaxpr.eqns:
        total += 1
        for value in eqn.params.values():
            for sub in value if isinstance(value, (tuple, list)) else (value,):
                inner = getattr(sub, "jaxpr", sub)  # ClosedJaxpr -> Jaxpr
                if hasattr(inner, "eqns"):
                    total += _equations(inner)
    return total


def program_size(model, context, ports: dict, options) -> int:
    """Equations (`jax.make_jaxpr`, sub-programs included) of the whole simulation program `jaxonomy.simulate`
    compiles for `model` recording `ports` under `options`: traced from shapes, nothing is compiled or
    computed. Once per structure, solver and set of ports (warm runs reuse the count). A model that cannot
    be traced this way (a block that needs concrete values) counts 0."""
    key = (str(options.ode_solver_method), tuple(ports))
    sizes = _SIZES.setdefault(model, {})
    size = sizes.get(key)
    if size is None:
        import jax

        import jaxonomy as jx

        def run(ctx):
            return jx.simulate(model.diagram, ctx, (0.0, 1.0), options, recorded_signals=ports).outputs

        try:
            size = _equations(jax.make_jaxpr(run)(context).jaxpr)
        except Exception:  # noqa: BLE001 - a program that cannot be traced alone counts 0: the run itself
            size = 0  # reports its error, and the worker's memory cap still holds
        sizes[key] = size
    return size


def check_compile_memory(model, context, ports: dict, options) -> None:
    """Raise `ToolError` when compiling `model`'s simulation program would need more than the call's
    `compile_budget_mb` (estimated as `program_size` x `MB_PER_EQUATION`); nothing is checked without a
    budget."""
    limit = compile_budget_mb.get()
    if limit is None:
        return
    size = program_size(model, context, ports, options)
    needed = size * MB_PER_EQUATION
    if needed > limit:
        raise ToolError(f"the simulation program of this model has {size:,} operations; compiling it needs about "
                        f"{needed:,.0f} MB, over the server's compile limit of {limit:,.0f} MB "
                        f"(max_compile_memory_mb, {MB_PER_EQUATION} MB per operation). Use fewer states or "
                        "shorter formulas, fewer or smaller blocks, or record fewer signals")
