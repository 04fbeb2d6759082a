"""The event log: when each zero-crossing event fired (`record_event_times=True`).

With `SimulatorOptions(record_event_times=True)` the hybrid loop's carry holds
a log of fixed size, `max_event_times` entries (default 64) for all events together: the
time of each event in the order they fired, and which event it was (its index
in `plan.zero_crossings`, which is `diagram.zero_crossing_events.events`).
`HybridLoop._apply_events` appends one entry per event that fires (several at
one instant: one each, in index order). Entries past the end are dropped;
the per-event counts the loop keeps anyway (`event_counts`) still count them,
so the number that did not fit is known.

`SimulationResults.event_times` is built from the log:

- a host run: `EventTimes`, a dict `{event index: float64 array of its
  times}` with one key per zero-crossing event; `dropped` says how many
  events did not fit, and a `UserWarning` says so too;
- under `jax.jit` / `vmap` / autodiff: a dict `{event index: array of shape
  (max_event_times,)}`, the event's times first and NaN after (shapes must
  be static), with a warning from the compiled run when events were dropped.

`None` when the option is off or the system has no zero-crossing events.
Without the option the carry has no log: nothing is traced or copied.

Cost: each of the log's two arrays is a loop-carried array of its own
(`CarryPack.LOOSE`: an iteration does not copy it), and XLA's CPU runtime
keeps a loop on its sequential path only while every array the body touches
is at most 512 bytes (docs/architecture.md), so the default, 64 entries, is
the longest log that costs next to nothing. A bouncing ball over [0, 8] (5
bounces) on the shared 2-core machine, minimum of 301 runs: 0.08-0.13 ms
without the log, 0.15-0.17 ms with 64 entries, 0.25-0.30 ms with 65 and
0.17-0.26 ms with 1000 (medians 0.4-0.7 ms).
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["EventTimes", "empty_log", "log_events", "host_event_times", "traced_event_times"]


class EventTimes(dict):
    """`{zero-crossing event index: times}` of a host run; `dropped` is how many events fired
    after the log (`SimulatorOptions.max_event_times` entries) was full and are not in it."""

    dropped: int = 0


def empty_log(capacity: int) -> tuple:
    """(times, event indices) of an empty log: +inf and -1 everywhere. The indices are float64
    (exact for any count of events): a host run hands float64 arrays back at no conversion."""
    return jnp.full((capacity,), jnp.inf), jnp.full((capacity,), -1.0)


def log_events(log_t, log_z, counts, t_event, trig) -> tuple:
    """The log with one entry (t_event, k) appended per fired event k (`trig`), after the
    `sum(counts)` events logged or dropped so far; entries past the end are dropped."""
    n_events = trig.shape[0]
    at = jnp.sum(counts) + jnp.cumsum(trig.astype(jnp.int64)) - 1
    at = jnp.where(trig, at, log_t.shape[0])  # out of range: not written
    log_t = log_t.at[at].set(jnp.broadcast_to(t_event, (n_events,)).astype(log_t.dtype), mode="drop")
    log_z = log_z.at[at].set(jnp.arange(n_events, dtype=log_z.dtype), mode="drop")
    return log_t, log_z


def _dropped_message(dropped: int, capacity: int) -> str:
    return (f"record_event_times: {dropped} zero-crossing event(s) fired after the event log of {capacity} entries "
            f"was full and are missing from results.event_times; raise SimulatorOptions(max_event_times=...)")


def host_event_times(log_t, log_z, counts) -> EventTimes:
    """`results.event_times` of a host run, from the final carry's log (NumPy arrays)."""
    log_t, log_z, counts = np.asarray(log_t), np.asarray(log_z), np.asarray(counts)
    out = EventTimes({k: log_t[log_z == k].copy() for k in range(counts.shape[0])})
    out.dropped = int(max(int(np.sum(counts)) - log_t.shape[0], 0))
    if out.dropped:
        warnings.warn(_dropped_message(out.dropped, log_t.shape[0]), stacklevel=4)
    return out


def traced_event_times(log_t, log_z, counts) -> dict:
    """`results.event_times` under a trace: per event, its times first, then NaN."""
    capacity = log_t.shape[0]
    dropped = jnp.maximum(jnp.sum(counts) - capacity, 0)

    def warn(d):
        d = int(np.max(np.asarray(d)))  # under vmap: the largest of the batch
        if d > 0:
            warnings.warn(_dropped_message(d, capacity), stacklevel=2)

    jax.debug.callback(warn, dropped)
    out = {}
    for k in range(counts.shape[0]):
        mine = jnp.where(log_z == k, log_t, jnp.inf)
        # The log is in time order, so a stable sort moves this event's entries to the front in order.
        ordered = jnp.sort(mine)
        out[k] = jnp.where(jnp.isfinite(ordered), ordered, jnp.nan)
    return out
