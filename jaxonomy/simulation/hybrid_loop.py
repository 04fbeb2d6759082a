"""The hybrid loop: ODE steps, periodic updates and zero-crossing events.

One loop iteration is either a periodic tick (discrete updates of every due
block, all reading the pre-update state, then any event the update itself
triggers) or one solver step attempt. An accepted step whose guards change
sign is cut at the crossing, located on the solver's dense output
(`crossings.search`); the reset maps then run. Each iteration stages at most two
recording rows (before and after a jump); an outer loop copies the stage into
the recording buffers. In host and forward runs the loop is *phased*: a step
that finds a crossing ends the step loop, and the outer loop locates and
applies the event (`HybridLoop.run`); reverse mode and batches handle it
inside the step.

The loop is a pure function of arrays, compiled once per structure by
`simulator.Program`. How it is laid out for XLA's CPU runtime (staging, packed
carries) is explained in docs/architecture.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..framework.plan import EvaluationPlan
from .carry import Carry, CarryPack, Status, packed_while
from .crossings import DIRECTION_CODES, TINY, search, triggered
from .event_log import empty_log, log_events
from .schedule import NEVER, Schedule
from .solvers.base import Tolerances
from .step_end import GuardSets
from .time_scales import guard_signal_sources, guard_step_cap

__all__ = ["HybridLoop"]


_PROBES = (0.25, 0.5, 0.75)
_STATELESS_STEPS = 1000


def _where(flag, a, b):
    """`jnp.where(flag, a, b)`, or `a` itself when both are the same value (no kernel)."""
    return a if a is b else jnp.where(flag, a, b)


def _select_but(flag, a: Carry, b: Carry, **fields) -> Carry:
    """`where(flag, a, b)` field by field, except `fields`, which are set as given."""
    blank = {name: None for name in fields}
    return jax.tree_util.tree_map(lambda x, y: _where(flag, x, y), a._replace(**blank),
                                  b._replace(**blank))._replace(**fields)


class HybridLoop:
    """Everything static about one simulation program."""

    def __init__(self, plan: EvaluationPlan, template_states: tuple, solver, options, record_ports, buffer_rows: int,
                 differentiable_events: bool, staged: bool = True):
        self.plan = plan
        # Rows are staged in small arrays and copied to the buffers every few
        # iterations (`run`): see `_stage_rows`. A reverse-mode loop cannot nest
        # loops, so it writes every iteration (`staged=False`).
        self.staged = staged
        self.K = 2  # stage rows; set from the recorded shapes by `init`
        self.phased = False  # events handled by the outer loop (`run`); set by `init`
        self.solver = solver
        self.options = options
        self.record_ports = list(record_ports)
        self.recording = bool(self.record_ports)
        self.B = int(buffer_rows) if self.recording else 0
        self.differentiable_events = differentiable_events
        cont = tuple(s.continuous_state for s in template_states if s.continuous_state is not None)
        _, self._unravel = ravel_pytree(cont)
        self.cont_index = [i for i, s in enumerate(template_states) if s.continuous_state is not None]
        self.projects = any(leaf._project is not None for leaf in plan.leaves)
        self.schedule = Schedule([(e.update.period, e.update.offset, e.update.absolute) for e in plan.periodic])
        self.entry_group = np.asarray(self.schedule.entry_group, dtype=np.int64)
        self.codes = np.asarray([DIRECTION_CODES[z.event.direction] for z in plan.zero_crossings], dtype=np.int64)
        self.terminal = np.asarray([z.event.terminal for z in plan.zero_crossings], dtype=bool)
        # Guards read once per accepted step, at its end (step_end.py); None when there are none.
        self.step_end = GuardSets.of(plan)
        # Entries of the event log (`record_event_times`, event_log.py); 0: no log in the carry.
        self.log_capacity = int(options.max_event_times) if options.record_event_times and self.codes.size else 0
        self.tol = Tolerances(
            rtol=options.rtol, atol=options.atol,
            h_min=options.min_minor_step_size or 0.0,
            h_max=min(options.max_minor_step_size or np.inf, options.max_major_step_length or np.inf),
        )
        self.max_steps = int(options.max_steps) if options.max_steps else 1_000_000
        # Sources whose time-varying output reaches a guard: they cap the step (time_scales.py).
        self.guard_sources = guard_signal_sources(plan)
        self.max_major = int(options.max_major_steps) if options.max_major_steps else np.iinfo(np.int64).max

    # -- state packing ------------------------------------------------------------
    def split(self, states: tuple):
        cont = tuple(states[i].continuous_state for i in self.cont_index)
        xc, _ = ravel_pytree(cont)
        rest = tuple(s.__class__(name=s.name, continuous_state=None, discrete_state=s.discrete_state, mode=s.mode,
                                 cache=s.cache) for s in states)
        return xc.astype(jnp.float64) if xc.size else jnp.zeros((0,), jnp.float64), rest

    def join(self, xc, rest: tuple) -> tuple:
        if not self.cont_index:
            return rest
        cont = self._unravel(xc)
        states = list(rest)
        for j, i in enumerate(self.cont_index):
            s = rest[i]
            states[i] = s.__class__(name=s.name, continuous_state=cont[j], discrete_state=s.discrete_state,
                                    mode=s.mode, cache=s.cache)
        return tuple(states)

    def rhs(self, params, ext, rest):
        def f(t, xc):
            if xc.size == 0:
                return xc
            derivs = self.plan.derivatives(t, self.join(xc, rest), params, ext)
            flat, _ = ravel_pytree(tuple(derivs[i] for i in self.cont_index))
            return flat.astype(jnp.float64)

        return f

    def guards(self, t, xc, rest, params, ext):
        """Every guard at (t, xc): step ends, event points, after resets and updates."""
        if self.step_end is None:
            return self.plan.guards(t, self.join(xc, rest), params, ext)
        return self.step_end.every(t, self.join(xc, rest), params, ext)

    def located_guards(self, t, xc, rest, params, ext, reference):
        """The guards read inside a step and by the event search: every guard but the
        step-end ones, whose slots hold `reference` (step_end.py)."""
        if self.step_end is None:
            return self.plan.guards(t, self.join(xc, rest), params, ext)
        return self.step_end.located(t, self.join(xc, rest), params, ext, reference)

    def record_values(self, t, xc, rest, params, ext) -> tuple:
        if not self.record_ports:
            return ()
        vals = self.plan.outputs(t, self.join(xc, rest), params, ext, self.record_ports)
        return tuple(jnp.asarray(v) for v in vals)

    def record_shapes(self, t0, states, params, ext):
        def f(states):
            xc, rest = self.split(states)
            return self.record_values(t0, xc, rest, params, ext)

        return jax.eval_shape(f, states)

    # -- time base ------------------------------------------------------------------
    def group_times(self, t0, ticks, den):
        """Time of each group's next update. Relative groups count ticks from t0,
        absolute ones from 0. `den` is traced (it rides in the carry): XLA would turn
        a division by a constant into a multiplication, one ulp off the grid."""
        # Ticks that never come are zeroed before dividing, so no derivative sees
        # NEVER / den**2 (reverse mode would multiply its overflow by zero: NaN).
        never = ticks >= NEVER
        base = jnp.where(never, 0, ticks).astype(jnp.float64) / den
        times = jnp.where(jnp.asarray(self.schedule.absolute), base, t0 + base)
        return jnp.where(never, jnp.inf, times)

    def first_ticks(self, t0, origin=None):
        """Each group's first tick at or after t0. Ticks count from `origin` (the run's
        t0 unless a segmented run says otherwise) for relative groups, from 0 for
        absolute ones: the first offset + k*period at or after t0, and a one-shot
        update in the past never fires."""
        sch = self.schedule
        ticks = jnp.asarray(sch.offset_ticks, dtype=jnp.int64)
        if origin is None and not np.any(sch.absolute):
            return ticks
        origin = t0 if origin is None else origin
        period = jnp.asarray(sch.period_ticks)
        finite = period < NEVER
        elapsed = (t0 - jnp.where(jnp.asarray(sch.absolute), 0.0, origin)) * float(sch.denominator)
        late = elapsed > ticks.astype(jnp.float64) + 1e-9
        k = jnp.ceil((elapsed - ticks) / jnp.where(finite, period, 1).astype(jnp.float64) - 1e-9)
        first = jnp.where(finite & late, ticks + k.astype(jnp.int64) * jnp.where(finite, period, 0), ticks)
        return jnp.where(~finite & late, NEVER, first)

    # -- init -----------------------------------------------------------------------
    def _initial_h(self, f, t0, xc, aux):
        return self.solver.initial_h(f, t0, xc, aux, self.tol)

    def init(self, t0, tf, states, params, ext, isolate: bool = False, origin=None, resume=None) -> Carry:
        """The carry at t0. With `isolate`, everything but the zeroed buffers is
        computed inside a conditional: XLA's CPU runtime then sees a top level of a
        few operations and runs it on the calling thread, instead of handing the
        program to its thread pool (a fixed cost, bench/README.md). `resume=(go_on, packs)` makes
        that conditional continue a host run instead when `go_on` holds: the carry
        comes from `packs()` (the pack groups of the previous chunk's last carry,
        which ended flushed), with an empty stage and buffers."""
        shapes = self.record_shapes(t0, states, params, ext)
        self.K = self._stage_rows(shapes)
        # Events leave the step loop for the outer loop when there is one to run them:
        # the step loop then has no conditional, and XLA's cost estimate of the program
        # takes the larger of a step and an event rather than their sum.
        self.phased = bool(self.staged and self.codes.size and (not self.recording or self.K > 2))
        if isolate:
            carry_shapes = jax.eval_shape(self._init_small, t0, tf, states, params, ext, origin)
            # The branch hands back the carry packed as the loop carries it (`CarryPack`):
            # the loop's own packing of the unpacked slices then folds away, and the
            # top level keeps few enough kernels for XLA's sequential path.
            pack = CarryPack(carry_shapes)

            def packed(branch):
                def run(*args):
                    c = branch(*args)
                    return pack.pack(c), pack.side(c)[2:]
                return run

            if resume is None:
                # The other branch (a NaN t0) is a carry of zeros that stops at once.
                def other(*_):
                    zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), carry_shapes)
                    return zeros._replace(status=jnp.asarray(Status.NONFINITE, zeros.status.dtype))
                go_on = t0 != t0
            else:
                go_on, previous = resume

                def other(*_):
                    empty = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), pack.side(carry_shapes))
                    c = pack.unpack(previous(), (None, None) + empty[2:])
                    return c._replace(idx=jnp.zeros_like(c.idx))

            packs, stage = jax.lax.cond(go_on, packed(other), packed(self._init_small),
                                        t0, tf, states, params, ext, origin)
            small = pack.unpack(packs, (None, None) + stage)
        else:
            small = self._init_small(t0, tf, states, params, ext, origin)
        K = self.K
        carry = small._replace(buf_t=jnp.zeros((self.B + K,)),
                               buf_y=tuple(jnp.zeros((self.B + K,) + s.shape, s.dtype) for s in shapes))
        # The first row waits in the stage (the loop's first flush writes it) unless
        # the stage is too small to take two more.
        return carry if self.K > 2 else self.flush(carry)

    def _init_small(self, t0, tf, states, params, ext, origin=None) -> Carry:
        """The carry at t0 without the recording buffers; the first row is staged."""
        xc, rest = self.split(states)
        f = self.rhs(params, ext, rest)
        aux = self.solver.init(f, t0, xc)
        if self.solver.adaptive:
            h = self._initial_h(f, t0, xc, aux)
        else:
            h = jnp.asarray(self.solver.step_size, jnp.float64)
        h = jax.lax.stop_gradient(jnp.minimum(h, jnp.maximum(tf - t0, 1e-300)))
        shapes = self.record_shapes(t0, states, params, ext)
        K = self.K
        carry = Carry(
            t=jnp.asarray(t0, jnp.float64), xc=xc, rest=rest, aux=aux, h=h, ticks=self.first_ticks(t0, origin),
            den=jnp.asarray(float(self.schedule.denominator)), w0=self._guards_leaving(t0, xc, rest, params, ext),
            status=jnp.asarray(Status.RUNNING), n_iter=jnp.asarray(0), n_accepted=jnp.asarray(0),
            n_rejected=jnp.asarray(0), n_major=jnp.asarray(0),
            event_counts=jnp.zeros((len(self.codes),), jnp.int64), zeno_count=jnp.asarray(0),
            t_last_event=jnp.asarray(-jnp.inf), buf_t=None, buf_y=None,
            idx=jnp.asarray(0), pend_t=jnp.zeros((K,)),
            pend_y=tuple(jnp.zeros((K,) + s.shape, s.dtype) for s in shapes), pend_n=jnp.asarray(0),
            iter_stop=jnp.asarray(np.iinfo(np.int64).max),
        )
        if self.log_capacity:
            log_t, log_z = empty_log(self.log_capacity)
            carry = carry._replace(log_t=log_t, log_z=log_z)
        if self.phased:
            dense = jax.eval_shape(lambda: self.solver.attempt(f, carry.t, xc, h, aux, self.tol).dense)
            carry = carry._replace(
                ev_pending=jnp.asarray(0), ev_h=jnp.zeros(()),
                ev_dense=jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), dense),
                ev_w=jnp.zeros((len(_PROBES) + 2,) + carry.w0.shape))
        row = self.record_values(t0, xc, rest, params, ext)
        return self._write(carry, (t0, row), (t0, row), 1)

    def _stage_rows(self, shapes) -> int:
        """Rows of the stage. XLA's CPU runtime runs a loop body on its cheap
        sequential path only while every buffer the body touches is at most 512
        bytes; writing into the recording buffers on every iteration costs
        several microseconds per step. So the inner loop writes into a stage of
        at most 512 bytes per array, and the outer loop copies it out when full.
        Two rows (a flush every iteration) where staging cannot work."""
        if not self.staged or not self.recording:
            return 2
        row_bytes = max([8] + [int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize for s in shapes])
        rows = min(64, 512 // row_bytes)
        return int(rows) if rows >= 4 else 2

    def _write(self, c: Carry, first, second, n_new) -> Carry:
        """Stage up to two rows at `pend_n`; `flush` copies the stage into the buffers."""
        if not self.recording:
            return c
        t_rows = jnp.stack([jnp.asarray(first[0], jnp.float64), jnp.asarray(second[0], jnp.float64)])
        y_rows = tuple(jnp.stack([a1, a2]).astype(p.dtype) for p, a1, a2 in zip(c.pend_y, first[1], second[1]))
        at = c.pend_n
        pend_t = jax.lax.dynamic_update_slice(c.pend_t, t_rows, (at,))
        pend_y = tuple(jax.lax.dynamic_update_slice(p, r, (at,) + (0,) * (p.ndim - 1))
                       for p, r in zip(c.pend_y, y_rows))
        return c._replace(pend_t=pend_t, pend_y=pend_y, pend_n=at + n_new)

    def flush(self, c: Carry) -> Carry:
        """Copy the whole stage to the buffers at `idx` (rows past `pend_n` are
        overwritten later or never read) and advance `idx`."""
        if not self.recording:
            return c
        buf_t = jax.lax.dynamic_update_slice(c.buf_t, c.pend_t, (c.idx,))
        buf_y = tuple(jax.lax.dynamic_update_slice(b, p, (c.idx,) + (0,) * (b.ndim - 1))
                      for b, p in zip(c.buf_y, c.pend_y))
        return c._replace(buf_t=buf_t, buf_y=buf_y, idx=c.idx + c.pend_n, pend_n=jnp.zeros_like(c.pend_n))

    # -- loop -----------------------------------------------------------------------
    def cond(self, c: Carry, tf) -> jax.Array:
        """Keep going (outer loop): running, within the chunk, room for two more rows."""
        running = (c.status == Status.RUNNING) & (c.n_iter < c.iter_stop)
        if not self.recording:
            return running
        return running & (c.idx + c.pend_n + 2 <= self.B)

    def cond_inner(self, c: Carry, tf) -> jax.Array:
        """Keep stepping (inner loop): as `cond`, the stage has room for two rows, and
        no event waits for the outer loop."""
        keep = self.cond(c, tf)
        if self.recording:
            keep = keep & (c.pend_n + 2 <= self.K)
        if self.phased:
            keep = keep & (c.ev_pending == 0)
        return keep

    def body_flat(self, c: Carry, t0, tf, params, ext) -> Carry:
        """One iteration and its flush (reverse mode, and stages of two rows)."""
        return self.flush(self.body(c, t0, tf, params, ext))

    def run(self, c: Carry, t0, tf, params, ext) -> Carry:
        """Iterate until `cond` fails: an inner loop steps and fills the stage; the
        outer one flushes it and, in a phased loop, locates and applies the event an
        inner step found (`_event_phase`). Both loops carry the state packed
        (`CarryPack`); the outer body is a few kernels, for XLA's sequential path."""
        if not self.phased and (not self.recording or self.K <= 2):
            return packed_while(lambda c: self.cond(c, tf), lambda c: self.body_flat(c, t0, tf, params, ext), c)
        pack = CarryPack(c)
        no_buffers = (None, None)

        def inner_cond(state):
            return self.cond_inner(pack.unpack(state[0], no_buffers + state[1]), tf)

        def inner_step(state):
            new = self.body(pack.unpack(state[0], no_buffers + state[1]), t0, tf, params, ext)
            return pack.pack(new), (new.pend_t, new.pend_y)

        def outer_cond(state):
            return self.cond(pack.unpack(state[0], state[1] + state[2]), tf)

        def steps(packs, stage):
            return jax.lax.while_loop(inner_cond, inner_step, (packs, stage))

        def event(packs, stage):
            new = self._event_phase(pack.unpack(packs, no_buffers + stage), tf, params, ext)
            return pack.pack(new), (new.pend_t, new.pend_y)

        def outer_step(state):
            if self.phased:
                waiting = pack.field(state[0], "ev_pending") != 0
                packs, stage = jax.lax.cond(waiting, event, steps, state[0], state[2])
            else:
                packs, stage = steps(state[0], state[2])
            new = self.flush(pack.unpack(packs, state[1] + stage))
            return pack.pack(new), (new.buf_t, new.buf_y), (new.pend_t, new.pend_y)

        packs, buffers, stage = jax.lax.while_loop(
            outer_cond, outer_step, (pack.pack(c), (c.buf_t, c.buf_y), (c.pend_t, c.pend_y)))
        return pack.unpack(packs, buffers + stage)

    def body(self, c: Carry, t0, tf, params, ext) -> Carry:
        """One iteration, a tick or a step attempt; its rows go to the stage."""
        # The buffers stay out of the branches: under vmap a branch becomes a select,
        # which would copy every buffer on every iteration.
        buffers = (c.buf_t, c.buf_y)
        c = c._replace(buf_t=None, buf_y=None)
        if self.schedule.num_groups:
            t_tick = jnp.min(self.group_times(t0, c.ticks, c.den))
            at_tick = (c.t >= t_tick) & (c.t < tf)
            c = jax.lax.cond(at_tick, lambda c: self._tick(c, t0, params, ext),
                             lambda c: self._step(c, t_tick, tf, params, ext, t0), c)
        else:
            c = self._step(c, jnp.asarray(jnp.inf), tf, params, ext, t0)
        c = c._replace(n_iter=c.n_iter + 1, buf_t=buffers[0], buf_y=buffers[1])
        return self._update_status(c, tf)

    def _update_status(self, c: Carry, tf) -> Carry:
        return c._replace(status=jnp.where(c.status != Status.RUNNING, c.status,
                                           jnp.where(c.t >= tf, Status.DONE,
                                                     jnp.where(c.n_iter >= self.max_steps, Status.MAX_STEPS,
                                                               jnp.where(c.n_major > self.max_major,
                                                                         Status.MAX_MAJOR, Status.RUNNING)))))

    def _event_phase(self, c: Carry, tf, params, ext) -> Carry:
        """Locate and apply the event an inner step found (phased loops). The carry is
        still at that step's start; the step's attempt waits in the `ev_` fields."""
        active = self.plan.guards_active(self.join(c.xc, c.rest))  # modes only: the step left them
        c_event = c._replace(ev_pending=jnp.zeros_like(c.ev_pending))
        c_event = self._locate_and_apply(c_event, c.ev_h, c.ev_dense, params, ext, *self._bracket(c.ev_w, active))
        return self._update_status(c_event, tf)

    def _tick(self, c: Carry, t0, params, ext) -> Carry:
        times = self.group_times(t0, c.ticks, c.den)
        group_due = times == jnp.min(times)
        due = group_due[jnp.asarray(self.entry_group)] if self.entry_group.size else jnp.zeros((0,), bool)
        states = self.join(c.xc, c.rest)
        states = self.plan.discrete_update(c.t, states, params, ext, due)
        xc, rest = self.split(states)
        period = jnp.asarray(self.schedule.period_ticks)
        ticks = jnp.where(group_due, jnp.where(period >= NEVER, NEVER, c.ticks + period), c.ticks)
        c = c._replace(xc=xc, rest=rest, ticks=ticks, n_major=c.n_major + 1)
        # An update can itself trigger a zero crossing (e.g. a guard on a discrete state).
        w1 = self.guards(c.t, xc, rest, params, ext)
        trig = triggered(self.codes, c.w0, w1) & self.plan.guards_active(self.join(xc, rest))
        c = jax.lax.cond(jnp.any(trig), lambda c: self._apply_events(c, c.t, c.xc, trig, params, ext, None),
                         lambda c: c._replace(w0=self._guards_leaving(c.t, c.xc, c.rest, params, ext)), c)
        row = self.record_values(c.t, c.xc, c.rest, params, ext)
        c = self._write(c, (c.t, row), (c.t, row), 1)
        aux = self.solver.init(self.rhs(params, ext, c.rest), c.t, c.xc)
        return c._replace(aux=aux)

    def _step(self, c: Carry, t_tick, tf, params, ext, t0=None) -> Carry:
        t_end = jnp.minimum(tf, t_tick)
        span = t_end - c.t
        h = c.h
        if not self.cont_index and self.codes.size and t0 is not None:
            # No state to control the step: guards of time alone (a sine into a
            # comparator) are sampled on a fine grid so no crossing is skipped.
            h = jnp.minimum(h, (tf - t0) / _STATELESS_STEPS)
        if self.guard_sources and t0 is not None:
            h = jnp.minimum(h, guard_step_cap(self.plan, self.guard_sources, params, t0, tf))
        # Land exactly on t_end when the step would reach it (or nearly): the same as
        # min(h, span) with a snap, written with one comparison less for XLA.
        snap = h >= span * (1 - 1e-12)
        h = jnp.where(snap, span, h)
        f = self.rhs(params, ext, c.rest)
        res = self.solver.attempt(f, c.t, c.xc, h, c.aux, self.tol)
        h_next = jax.lax.stop_gradient(jnp.clip(res.h_next, self.tol.h_min, self.tol.h_max))
        accepted = res.accepted | (self.tol.h_min > 0) & (h <= self.tol.h_min)
        t1 = jnp.where(snap, t_end, c.t + h)
        too_small = ~accepted & (h_next < 1e-14 * jnp.maximum(1.0, jnp.abs(c.t)))
        status = jnp.where(res.failed, Status.NONFINITE, jnp.where(too_small, Status.STEP_TOO_SMALL, c.status))
        ok = accepted & ~res.failed

        def rejected(c):
            return c._replace(h=jnp.where(snap, jnp.minimum(h_next, span), h_next), aux=res.aux,
                              n_rejected=c.n_rejected + 1)

        def take(c):
            x1, aux1 = res.x1, res.aux
            if self.projects:
                # Manifold retraction declared by a block (`project=`), after every accepted step.
                x1, _ = self.split(self.plan.project(t1, self.join(x1, c.rest)))
                aux1 = self.solver.init(f, t1, x1)  # the solver restarts from the projected state
            x1_states = self.join(x1, c.rest)
            active = self.plan.guards_active(x1_states)
            if self.step_end is None:
                w1 = self.guards(t1, x1, c.rest, params, ext)
            else:  # step-end guards are read at accepted steps only (a rejected one is discarded)
                w1 = jax.lax.cond(ok, lambda: self.guards(t1, x1, c.rest, params, ext),
                                  lambda: self.located_guards(t1, x1, c.rest, params, ext, c.w0))
            c = c._replace(h=h_next, n_accepted=c.n_accepted + 1)
            if not self.codes.size:
                trig_any = jnp.asarray(False)
            else:
                # Probe the dense output inside the step too, so a guard that changes
                # sign twice within one long step is not missed.
                thetas = jnp.asarray(_PROBES)
                w_in = jax.vmap(lambda th: self.located_guards(
                    c.t + th * h, self.solver.interpolate(res.dense, th), c.rest, params, ext, c.w0))(thetas)
                w1_located = w1 if self.step_end is None else jnp.where(self.step_end.at_end, c.w0, w1)
                ws = jnp.concatenate([c.w0[None], w_in, w1_located[None]])
                # A rejected attempt's crossings are not located: the step is retried.
                trig_any = jnp.any(self._crossed(ws, active)) & ok
                if self.step_end is not None:
                    # Step-end guards that changed over the step; their event is at its end
                    # unless a located one comes first (and then they are read there).
                    end_trig = triggered(self.codes, c.w0, w1) & active & jnp.asarray(self.step_end.at_end)
                    end_any = jnp.any(end_trig) & ok & ~trig_any

            def plain(c):
                row = self.record_values(t1, x1, c.rest, params, ext)
                c = c._replace(t=t1, xc=x1, aux=aux1, w0=w1)
                return self._write(c, (t1, row), (t1, row), 1)

            def event(c):
                # The bracket is computed here: a step without events should not pay for it.
                return self._locate_and_apply(c, h, res.dense, params, ext, *self._bracket(ws, active))

            def at_end(c):
                # Step-end guards fired: their event is at the step's end, with no search.
                return self._apply_events(c, t1, x1, end_trig, params, ext, c.xc, h)

            if not self.codes.size:
                return plain(c)
            stepped_fn = plain  # a step the outer loop need not see
            if self.step_end is not None:
                located_or_plain = plain if self.phased else lambda c: jax.lax.cond(trig_any, event, plain, c)

                def stepped_fn(c):
                    return jax.lax.cond(end_any, at_end, located_or_plain, c)

                if not self.phased:
                    return stepped_fn(c)
            if self.phased:
                # Leave the carry at the step's start and the attempt for the outer loop
                # (`_event_phase`); the step loop stops. The stage is plain's: a waiting
                # step keeps `pend_n`, so the row plain wrote is overwritten later.
                # The attempt is written either way (read only while an event waits), so
                # only the fields that differ are selected. Its bracket is found by the
                # event phase, from the guard values at the probes.
                c = c._replace(ev_h=h, ev_dense=res.dense, ev_w=ws)
                waiting = c._replace(ev_pending=jnp.ones_like(c.ev_pending))
                stepped = stepped_fn(c)
                return _select_but(trig_any, waiting, stepped, pend_t=stepped.pend_t, pend_y=stepped.pend_y)
            return jax.lax.cond(trig_any, event, plain, c)

        # Both outcomes are cheap to form; a select beats a conditional on CPU. The
        # stage is not selected: a rejected attempt leaves `pend_n` where it was, so
        # the rows it wrote past it are overwritten later (and never read).
        taken = take(c)
        unselected = {"pend_t": taken.pend_t, "pend_y": taken.pend_y}
        if self.phased:  # a waiting attempt is read only when `ev_pending` says so
            unselected.update(ev_h=taken.ev_h, ev_dense=taken.ev_dense, ev_w=taken.ev_w)
        c = _select_but(ok, taken, rejected(c), **unselected)
        return c._replace(status=jnp.where(c.status == Status.RUNNING, status, c.status))

    def _crossed(self, ws, active):
        """Per probe interval of a step, whether an active guard crossed (ws: the guard
        values at the step start, the probes and the step end)."""
        return jnp.any(jax.vmap(lambda a, b: triggered(self.codes, a, b) & active)(ws[:-1], ws[1:]), axis=1)

    def _bracket(self, ws, active):
        """(lo, hi, guards at lo): the first probe interval with a crossing, in step fractions."""
        k = jnp.argmax(self._crossed(ws, active))
        grid = jnp.asarray((0.0,) + _PROBES + (1.0,))
        return grid[k], grid[k + 1], ws[k]

    def _locate_and_apply(self, c: Carry, h, dense, params, ext, lo, hi, w0) -> Carry:
        interp = self.solver.interpolate
        t_a, x_a, rest = c.t, c.xc, c.rest
        active = self.plan.guards_active(self.join(x_a, rest))
        lo, hi = self._search(jnp.asarray(lo, jnp.float64), jnp.asarray(hi, jnp.float64),
                              jax.lax.stop_gradient((dense, t_a, h, rest, params, ext, w0, active)))
        # The crossing is located to the rounding of time. Where the guard that crossed is
        # an edge (`edge_detection`) or reads time itself (t - 0.3, a source into a
        # comparator), the event time then sits a few ulps into the triggered side, so every
        # later evaluation there sees the crossing: the trigger test below, the re-stepped
        # state's, the guards left after the resets. XLA may round t_a + theta * h
        # differently in each of them, and the reverse pass recomputes the step in another
        # program: a time guard read -5.5e-17 there, fired again one ulp later, and the
        # recomputed steps drifted from the recorded ones (gradients 9-13% off once
        # equinox's loop nested its checkpoints). A guard of the state alone is read on the
        # state at the event (re-stepped or interpolated, `confirms` below) and keeps its
        # ulp-level time (a margin on each bounce added up to 1e-13 s over six).
        margin = 4 * np.finfo(np.float64).eps * jnp.abs(t_a + hi * h) / jnp.maximum(jnp.abs(h), TINY)
        needs = self._needs_margin(jax.lax.stop_gradient((dense, t_a, h, rest, params, ext, w0, active)), hi)
        hi = jax.lax.stop_gradient(jnp.where(needs, jnp.minimum(hi + margin, 1.0), hi))
        theta = hi
        x_b = interp(jax.lax.stop_gradient(dense), theta)
        w_b = self.located_guards(t_a + theta * h, x_b, rest, params, ext, w0)
        trig = triggered(self.codes, w0, jax.lax.stop_gradient(w_b)) & active
        if self.differentiable_events:
            theta = self._implicit_theta(theta, h, dense, t_a, rest, params, ext, trig, w0)
        t_event = t_a + theta * h
        # The state at the event: a fresh step from t_a of length theta*h rather than the
        # interpolant, whose later stages may have seen the dynamics after the event (a
        # hold switching, an input jumping) and would be off by O(h * jump).
        restep = self.solver.attempt(self.rhs(params, ext, rest), t_a, x_a, theta * h, c.aux, self.tol)
        x_interp = interp(dense, theta)
        # Keep it only where it confirms the crossing: a guard on the state itself may sit
        # a hair before zero on the re-stepped solution and would fire twice. Only its
        # state is read (not its error estimate, which XLA then leaves out).
        w_restep = self.located_guards(t_event, restep.x1, rest, params, ext, w0)
        confirms = jnp.all(triggered(self.codes, w0, jax.lax.stop_gradient(w_restep)) == trig)
        good = jnp.all(jnp.isfinite(restep.x1)) & confirms
        x_event = jnp.where(good, restep.x1, x_interp)
        return self._apply_events(c, t_event, x_event, trig, params, ext, x_a, h)

    def _needs_margin(self, closure, hi):
        """Whether a guard triggered at step fraction `hi` is an edge or reads time itself
        (its derivative in t at a fixed state is not zero): its event time then gets a
        margin (`_locate_and_apply`). A guard of the state alone has a zero derivative here,
        which XLA folds away: the ball's events cost nothing more. (Its rate along the dense
        output as well, to keep the margin for guards driven by time more than by the
        state, made the ball's run 2x slower: 0.07 -> 0.14 ms.)"""
        dense, t_a, h, rest, params, ext, w0, active = closure
        t_hi, x_hi = t_a + hi * h, self.solver.interpolate(dense, hi)
        w_hi, rate_t = jax.jvp(lambda tt: self.located_guards(tt, x_hi, rest, params, ext, w0), (t_hi,),
                               (jnp.ones_like(t_hi),))
        at_hi = triggered(self.codes, w0, w_hi) & active
        return jnp.any(at_hi & ((rate_t != 0) | jnp.asarray(self.codes == 3)))

    def _search(self, lo, hi, closure):
        """`crossings.search` on this loop's guards along the dense output."""
        interp = self.solver.interpolate

        def guard_values(cl, th):
            dense, t_a, h, rest, params, ext, w0, _ = cl
            return self.located_guards(t_a + th * h, interp(dense, th), rest, params, ext, w0)

        return search(lo, hi, closure, guard_values, self.codes, self.options.zc_bisection_loop_count)

    def _implicit_theta(self, theta, h, dense, t_a, rest, params, ext, trig, w0):
        """Value `theta`; derivative -dg/(dg/dtheta) (implicit function theorem).

        The bisection result has no useful derivative; one Newton step on the
        triggered guard's interpolant gives it without moving the value."""
        first = jnp.argmax(trig)

        def g(th):
            return self.located_guards(t_a + th * h, self.solver.interpolate(dense, th), rest, params, ext,
                                       w0)[first]

        g_val, g_dot = jax.jvp(g, (theta,), (jnp.ones_like(theta),))
        g_dot = jax.lax.stop_gradient(g_dot)
        safe = jnp.abs(g_dot) > 1e-300
        step = jnp.where(safe, (g_val - jax.lax.stop_gradient(g_val)) / jnp.where(safe, g_dot, 1.0), 0.0)
        return theta - step

    def _guards_leaving(self, t, xc, rest, params, ext):
        """Guards after a reset. A sign-based guard left at exactly zero (a ball reset
        to the ground) takes the sign it is moving towards, so its next crossing counts."""
        w = self.guards(t, xc, rest, params, ext)
        if not self.codes.size:
            return w
        f = self.rhs(params, ext, rest)
        _, w_dot = jax.jvp(lambda tt, xx: self.guards(tt, xx, rest, params, ext),
                           (t, xc), (jnp.ones_like(t), f(t, xc)))
        sign_based = jnp.asarray(self.codes <= 2)
        return jnp.where(sign_based & (w == 0), jnp.sign(w_dot) * TINY, w)

    def _apply_events(self, c: Carry, t_event, x_event, trig, params, ext, x_prev, h_found=None) -> Carry:
        """Apply the resets of the triggered events at `t_event`. `x_prev` is the state
        at the start of the step that found them and `h_found` that step's size (both
        None for an event at a tick)."""
        states = self.join(x_event, c.rest)
        row_before = self.record_values(t_event, x_event, c.rest, params, ext)
        w_prev = self.guards(t_event, x_event, c.rest, params, ext)
        if self.step_end is not None:
            # The event point ends the step: step-end guards that changed since its start fire too.
            trig = trig | triggered(self.codes, c.w0, w_prev) & self.plan.guards_active(states) & \
                jnp.asarray(self.step_end.at_end)
        states = self.plan.apply_resets(t_event, states, params, ext, trig)
        # Cascades: a reset can make another block's guard jump across zero (a relay
        # switching a comparator downstream). Each event fires at most once per instant.
        rounds = min(len(self.codes) - 1, 3)
        if rounds > 0:
            def cascade(carry):
                k, states, trig, w_prev, _ = carry
                xc, rest = self.split(states)
                w_now = self.guards(t_event, xc, rest, params, ext)
                more = triggered(self.codes, w_prev, w_now) & self.plan.guards_active(states) & ~trig
                # Reset maps run only when one more event fired (an FMU's is a host call).
                states = jax.lax.cond(jnp.any(more), lambda s: self.plan.apply_resets(t_event, s, params, ext, more),
                                      lambda s: s, states)
                return k + 1, states, trig | more, w_now, jnp.any(more)

            # A loop, not an unrolled sequence: the reset code is traced once (compile time). It
            # stops at the first round in which nothing more fires, except in reverse mode
            # (unstaged), which differentiates loops of a fixed length only.
            start = (jnp.asarray(0), states, trig, w_prev, jnp.asarray(True))
            if self.staged:
                _, states, trig, _, _ = jax.lax.while_loop(lambda s: (s[0] < rounds) & s[4], cascade, start)
            else:
                _, states, trig, _, _ = jax.lax.fori_loop(0, rounds, lambda _, s: cascade(s), start)
        xc, rest = self.split(states)
        w_after = self._guards_leaving(t_event, xc, rest, params, ext)
        row_after = self.record_values(t_event, xc, rest, params, ext)
        zeno_dt = 1e-9 * jnp.maximum(1.0, jnp.abs(t_event))
        zeno_count = jnp.where(t_event - c.t_last_event < zeno_dt, c.zeno_count + 1, 0)
        status = jnp.where(jnp.any(trig & jnp.asarray(self.terminal)), Status.TERMINAL, c.status)
        status = jnp.where(zeno_count >= self.options.zeno_event_limit, Status.ZENO, status)
        f = self.rhs(params, ext, rest)
        aux = self.solver.init(f, t_event, xc)
        # The step after a reset: the controller's proposal, capped by the step that found
        # the event, which passed the error test on the equations before the reset. When
        # the dynamics after the reset are harder, the step is rejected and shrunk. An
        # event at a tick has no such step: the initial-step estimate at the new state
        # caps it. (That estimate is a cautious guess -- a ball reset to the ground gets
        # ~1e-3 s where its flight allows ~1 s -- and as the cap after every bounce it
        # made the ball take 29 steps instead of 11.)
        h = c.h
        if self.solver.adaptive:
            cap = self._initial_h(f, t_event, xc, aux) if h_found is None else h_found
            h = jax.lax.stop_gradient(jnp.minimum(h, cap))
        if self.log_capacity:
            c = c._replace(**dict(zip(("log_t", "log_z"), log_events(c.log_t, c.log_z, c.event_counts, t_event, trig))))
        c = c._replace(t=t_event, xc=xc, rest=rest, aux=aux, w0=w_after, h=h, n_major=c.n_major + 1,
                       event_counts=c.event_counts + trig.astype(jnp.int64), zeno_count=zeno_count,
                       t_last_event=t_event, status=status)
        if x_prev is None:  # event at a tick: the tick records the row after
            return c
        return self._write(c, (t_event, row_before), (t_event, row_after), 2)
