"""Memory estimates of a run, made before it starts and refused above the session's budget.

Blocks refuse their own parameter-sized arrays (`jaxonomy.framework.allocation`); what grows with
the *request* is estimated here, from shapes only (`jax.eval_shape`, nothing is computed):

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
from typing import Any, Mapping

import numpy as np

from jaxonomy.framework.allocation import element_budget

from .errors import ToolError

__all__ = ["port_elements", "state_elements", "check_elements_needed", "simulation_samples"]


def _size(tree: Any) -> int:
    import jax

    return sum(int(np.prod(np.shape(leaf))) for leaf in jax.tree_util.tree_leaves(tree))


def port_elements(ports: Mapping[str, Any], context: Any) -> int:
    """float64 elements one sample of `ports` ({name: OutputPort}) holds, from their shapes."""
    import jax

    total = 0
    for port in ports.values():
        try:
            total += _size(jax.eval_shape(port.eval, context))
        except Exception:  # noqa: BLE001 - a port that cannot be traced alone is sized by the run itself
            continue
    return total


def state_elements(model: Any, context: Any) -> int:
    """Continuous-state elements of a compiled model's context (every leaf block)."""
    total = 0
    for leaf in getattr(model, "_paths", {}).values():
        x = context[leaf.system_id].continuous_state
        total += _size(x) if x is not None else 0
    return total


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
