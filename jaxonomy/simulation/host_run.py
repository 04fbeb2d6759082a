"""Host mode: a `simulate` call with concrete inputs, run chunk by chunk.

`HostCall` is one host run (its program's compiled entry, the flat inputs,
what the results are built from). `_run_host` runs the first chunk and, while
the run goes on, the next ones, concatenating the recordings so nothing is
dropped; `_host_results` builds the `SimulationResults` (statistics lazily,
`_LazyStats`) or raises for a run that did not finish (`failures.py`).
`_LastHostCall` keeps the last call's conversions on the plan, so a repeated
call skips them (`_reuse_last_host_call`).
"""

from __future__ import annotations

from itertools import chain
from operator import is_
from time import monotonic
from typing import Any, Callable, NamedTuple

import jax
import numpy as np

from ..framework.errors import SimulationError
from ..framework.plan import context_arrays, context_from_arrays, get_plan
from .carry import Status
from .event_log import host_event_times
from .failures import _raise_for_status
from .host_inputs import _belongs_to, _time_value
from .host_output import HostOutput
from .program import Program
from .results import SimulationResults, SimulationStats

__all__ = ["HostCall"]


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
    event_times = None
    if program.loop.log_capacity:  # record_event_times (event_log.py)
        packs = layout.packs(host)
        event_times = host_event_times(*(program.pack.field(packs, f) for f in ("log_t", "log_z", "event_counts")))
    # Positional: a NamedTuple built from keywords costs more, on every call.
    return SimulationResults(final_context, time, outputs, None, _LazyStats(plan, layout, host),
                             None if time is None else len(time), event_times)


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
