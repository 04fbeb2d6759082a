"""Step-end guards: zero crossings evaluated once per accepted step, at its end.

A guard declared with `declare_zero_crossing(..., at_step_end=True)` is not a
function whose root is located: it is asked once after each accepted step,
and its event happens at that step's end. FMI's `completedIntegratorStep` is
the model (`jaxonomy.fmi.ModelicaFMUME`'s step events): an integrator calls it
after every accepted step, and a step event is handled at that step's end,
with no search.

The hybrid loop keeps both kinds of guard in one vector, in plan order, so
event indices, counts, resets and `w0` (the guard values at the current
point) are as before:

- *located* guards are evaluated at the end of every step attempt, at the
  probes inside it and at every point of the event search;
- *step-end* guards are evaluated only where the loop reads every guard: at
  the end of each accepted step, at an event point (which ends a step cut
  short by a located event, so they may fire with it), and after resets and
  periodic updates. Inside a step and during the search their slots hold the
  value from the step's start (`located(..., reference)`), so they never make
  a bracket.

A step-end guard fires when its value at a step end has changed, by its
direction, since the previous such point (`triggered` on the two values).
When only step-end guards fire over an accepted step, the hybrid loop applies
their events at the step's end time and state (`HybridLoop._step`); rows are
recorded before and after, as at any event.

`GuardSets.of(plan)` is None for a plan without step-end guards: such a
model traces exactly the code it traced before.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..framework.plan import EvaluationPlan, guard_scalar

__all__ = ["GuardSets"]


class GuardSets:
    """Which of a plan's guards are step-end guards, and how to evaluate either set."""

    def __init__(self, plan: EvaluationPlan):
        self.plan = plan
        self.at_end = np.asarray([z.event.at_step_end for z in plan.zero_crossings], dtype=bool)
        self.end_index = [int(z) for z in np.nonzero(self.at_end)[0]]
        self.located_index = [int(z) for z in np.nonzero(~self.at_end)[0]]

    @staticmethod
    def of(plan: EvaluationPlan) -> "GuardSets | None":
        """The guard sets of `plan`, or None when it has no step-end guard."""
        if not any(z.event.at_step_end for z in plan.zero_crossings):
            return None
        return GuardSets(plan)

    def _values(self, t, states, params, ext, which: list[int]) -> dict:
        ev = self.plan.evaluator(t, states, params, ext)
        out = {}
        for z in which:
            entry = self.plan.zero_crossings[z]
            leaf = self.plan.leaves[entry.leaf]
            g = entry.event.guard(t, states[entry.leaf], *ev.inputs(entry.leaf), **params[entry.leaf])
            out[z] = guard_scalar(f"{type(leaf).__name__} '{leaf.name}'", entry.label, g)
        return out

    def every(self, t, states, params, ext) -> jnp.ndarray:
        """Every guard at (t, states), in plan order. The step-end guards are traced first: a
        block whose located guards share one host call with its step-end guard (an FMU's event
        indicators and its `completedIntegratorStep` answer) then makes that call once, for both."""
        values = self._values(t, states, params, ext, self.end_index + self.located_index)
        return jnp.stack([values[z] for z in range(len(self.at_end))])

    def located(self, t, states, params, ext, reference) -> jnp.ndarray:
        """The located guards at (t, states), in plan order; each step-end guard's slot holds its
        value in `reference` (the guards at the step's start), so it never crosses there."""
        reference = jnp.asarray(reference, jnp.float64)
        values = self._values(t, states, params, ext, self.located_index)
        return jnp.stack([values[z] if z in values else reference[z] for z in range(len(self.at_end))])
