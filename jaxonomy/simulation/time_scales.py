"""Step caps for guards that depend on time through their inputs.

The step-size controller sees only the continuous state. A guard that reads a
time-varying input (a `Sine` into a `Relay`, a `Chirp` into a `Comparator`)
can change sign twice inside one long step while the state is trivial (an
integrator of a constant), and the probes at the step end and at 1/4, 1/2,
3/4 of it would not see it. So the loop caps the step at a fraction of the
time scale of every signal source that reaches a guard through direct
feedthrough; models whose guards read only states pay nothing.

The protocol: a leaf block may define

    signal_time_scale(self, t0, tf, **params) -> float | jax.Array | None

the shortest time over which its output can go up and down again over
[t0, tf] (a period for a sine, the shortest period of a chirp), or None when
its output needs no cap (constant, piecewise linear with its kinks as events).
`SourceBlock` (a user function of t) takes `time_scale=`; without one it
uses `unknown_time_scale`: the guards it feeds are probed `UNKNOWN_PROBES`
times over the run, as in a model without continuous state.
A guard fed by such a source is probed at least `PROBES_PER_SCALE` times per
time scale (the step is capped at time_scale * 4 / PROBES_PER_SCALE). Two
crossings closer together than that spacing can still be missed: a relay
threshold within 0.1 % of a sine's peak, for example.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

from ..framework.plan import EvaluationPlan

__all__ = ["PROBES_PER_SCALE", "UNKNOWN_PROBES", "unknown_time_scale", "guard_signal_sources", "guard_step_cap"]

# Probe points of a step: its end and three interior probes (hybrid_loop._PROBES).
_POINTS_PER_STEP = 4
PROBES_PER_SCALE = 32
# A source of unknown time scale (a user function of t): its guards are probed this often over the run.
UNKNOWN_PROBES = 1000


def unknown_time_scale(t0, tf):
    """The time scale that probes a guard `UNKNOWN_PROBES` times over [t0, tf]."""
    return (tf - t0) * (PROBES_PER_SCALE / UNKNOWN_PROBES)


def guard_signal_sources(plan: EvaluationPlan) -> tuple[int, ...]:
    """Indices of the leaves with a `signal_time_scale` whose output reaches a guard's
    inputs through direct feedthrough only (a state in between resolves it)."""
    found: set[int] = set()
    seen: set[tuple[int, int]] = set()
    stack: list[tuple[int, int]] = []
    for entry in plan.zero_crossings:
        for src in plan.sources[entry.leaf]:
            if src.kind == "output":
                stack.append((src.leaf, src.port))
    while stack:
        leaf, port = stack.pop()
        if (leaf, port) in seen:
            continue
        seen.add((leaf, port))
        if callable(getattr(plan.leaves[leaf], "signal_time_scale", None)):
            found.add(leaf)
        for k in plan.feedthrough(leaf, port):
            src = plan.sources[leaf][k]
            if src.kind == "output":
                stack.append((src.leaf, src.port))
    return tuple(sorted(found))


def guard_step_cap(plan: EvaluationPlan, leaves: Sequence[int], params, t0, tf):
    """The longest step over which the guards fed by `leaves` are probed safely (inf: none)."""
    cap = jnp.asarray(jnp.inf)
    for i in leaves:
        scale = plan.leaves[i].signal_time_scale(t0, tf, **params[i])
        if scale is not None:
            cap = jnp.minimum(cap, jnp.abs(jnp.asarray(scale, jnp.float64)) * (_POINTS_PER_STEP / PROBES_PER_SCALE))
    return jax.lax.stop_gradient(cap)
