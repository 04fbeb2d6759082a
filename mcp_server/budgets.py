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
"""

from __future__ import annotations

import math

from jaxonomy.framework.allocation import element_budget

from .errors import ToolError

__all__ = ["check_elements_needed", "simulation_samples"]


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
