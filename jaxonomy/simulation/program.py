"""`Program`: the compiled functions of one structure, and where they are kept.

A `Program` is keyed by the plan (the diagram's structure), the static
options, the recorded ports and the shapes of the state and parameters --
never by values. Parameters, initial states, t0 and tf are traced arrays, so a
new value never compiles again. Programs live on the system
(`system._plan_cache`), not in a process-wide table. `compile_count` says how
often they were traced.

A program runs in one of four modes: "host" (concrete inputs: compiled chunks
the host drives, `host_run.py`), "forward" and "reverse" (inside the user's
`jit`/`grad`/`vmap`: one fixed-size loop) and "batch" (`simulate_batch`).
"""

from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.compiling import engine_jit
from ..framework.plan import flat_mass_matrix
from ..precision import require_float64
from .carry import CarryPack, IntegerPack, Status
from .host_output import HostOutput
from .hybrid_loop import HybridLoop
from .options import SimulatorOptions, resolve_solver_name
from .solvers import make_solver

__all__ = ["Program", "get_program", "compile_count"]

# Host chunks: a run past this many rows takes another call of the same program; each
# chunk's buffers are zeroed and copied out whole, so a short run pays for larger ones
# (bench/README.md, "Host path").
_DEFAULT_CHUNK_ROWS = 1024
_DEFAULT_TRACED_ROWS = 2048
_DEFAULT_REVERSE_STEPS = 4096
_CHUNK_ITERATIONS = 50_000  # host runs return between chunks (progress, wall-time limit)


class Program:
    """The compiled functions for one structure and one set of static options."""

    def __init__(self, plan, states, options: SimulatorOptions, record_ports, mode: str, given: tuple = ()):
        self.plan = plan
        # Per leaf that declared an initial-state function: whether its state was set by hand
        # (`EvaluationPlan.given_initial_states`); () for the models that declare none.
        self.given = given
        self.options = options
        # "host", "forward" (traced, lax loop), "reverse" (checkpointed loop) or "batch" (`simulate_batch`)
        self.mode = mode
        mass = flat_mass_matrix(plan, states)
        self.solver_name = resolve_solver_name(options.ode_solver_method, mass is not None)
        solver = make_solver(self.solver_name, options, mass, reverse=mode == "reverse")
        if mode == "host":
            rows = options.buffer_length or _DEFAULT_CHUNK_ROWS
        else:
            rows = options.buffer_length or _DEFAULT_TRACED_ROWS
        if mode == "reverse" and not options.max_steps:
            options = options.replace(max_steps=max(_DEFAULT_REVERSE_STEPS, 20 * (options.max_major_steps or 0)))
        self.loop = HybridLoop(plan, states, solver, options, record_ports, rows,
                               differentiable_events=(mode != "host"), staged=mode in ("host", "forward"))
        self.trace_count = 0
        # Host programs: the `CarryPack` and the layout of the one output array
        # (`HostOutput`), set by `_layout` before the program is traced.
        self.pack = None
        self.out = None
        self._host_entries = {}
        # Threads (an MCP server's workers) may ask for the same entry at once: one
        # of them sets up the layout, and `pack`/`out` are never unset once set.
        self._entry_lock = threading.Lock()

    def host_entry(self, tree, t0, tf, origin, leaves):
        """(run, blank): the compiled host program for inputs flattened to `tree`, and
        the array that starts a run. `run(t0, tf, origin, prev, *leaves)` runs one
        chunk: from t0 when `prev` is `blank`, else on from the chunk `prev` returned.
        One program does both, so a long run compiles once. A flat argument list
        dispatches faster than nested pytrees (bench/README.md, "Host path")."""
        entry = self._host_entries.get(tree)
        if entry is None:
            with self._entry_lock:
                entry = self._host_entries.get(tree)
                if entry is None:
                    entry = self._host_entries[tree] = self._new_host_entry(tree, t0, tf, origin, leaves)
        return entry

    def _new_host_entry(self, tree, t0, tf, origin, leaves):
        def flat(t0, tf, origin, prev, *leaves):
            states, params, ext = jax.tree_util.tree_unflatten(tree, leaves)
            return self._run_impl(t0, tf, states, params, ext, origin, prev)

        def layout(t0, tf, origin, *leaves):
            states, params, ext = jax.tree_util.tree_unflatten(tree, leaves)
            return self._layout(t0, tf, states, params, ext, origin)

        size = jax.eval_shape(layout, t0, tf, origin, *leaves).shape
        blank = np.zeros(size)
        blank[0] = -1.0  # the header's status: no chunk ran yet
        return engine_jit(flat, nestable=False), jax.device_put(blank)  # host mode only: never nested

    def _loop(self, carry, t0, tf, params, ext):
        return self.loop.run(carry, t0, tf, params, ext)

    def _host_out(self, carry):
        """The packed carry, the recording buffers and the final states, in one
        float64 array (`host_output.py`: every output array of a call costs the
        host time). The stage is not handed over: a chunk ends flushed,
        and the next one starts with an empty stage."""
        return self.out.encode(carry, self._host_arrays(carry, self.pack)[0])

    def _host_arrays(self, carry, pack):
        """(arrays, number of buffers, final states): what a chunk hands back."""
        buffers = [carry.buf_t, *carry.buf_y] if self.loop.recording else []
        states = self.loop.join(carry.xc, carry.rest)
        return [*pack.pack(carry), *buffers, *jax.tree_util.tree_leaves(states)], len(buffers), states

    def _layout(self, t0, tf, states, params, ext, origin):
        """The output of a chunk that ran no iteration: traced (by `jax.eval_shape`)
        only to set up `pack` and `out` before the program itself is traced. They
        depend on the structure alone, so a second layout sets equal ones."""
        carry = self.loop.init(t0, tf, states, params, ext, origin=origin)
        pack = CarryPack(carry)
        arrays, n_buffers, final = self._host_arrays(carry, pack)
        out = HostOutput(pack, arrays, n_buffers, final)
        self.pack, self.out = pack, out
        return out.encode(carry, arrays)

    def _run_impl(self, t0, tf, states, params, ext, origin, prev):
        """One host chunk: init and the first chunk when `prev` is the blank array
        (one dispatch for most runs), else the next chunk from `prev`, the previous
        chunk's output. The loop counts periodic ticks from `origin`, or from t0 when
        it is None (a plain run: None is no input at all, so the common program has
        one argument less)."""
        self.trace_count += 1
        if self.given:  # only on the first chunk (a resumed one starts from `prev`)
            states = self.initial_states(t0, states, params, origin, first=prev[0] < 0)
        carry = self.loop.init(t0, tf, states, params, ext, isolate=True, origin=origin,
                               resume=(prev[0] >= 0, lambda: self.out.decode_packs(prev)))
        t0 = t0 if origin is None else origin
        carry = carry._replace(iter_stop=carry.n_iter + _CHUNK_ITERATIONS)
        return self._host_out(self._loop(carry, t0, tf, params, ext))

    def initial_states(self, t0, states, params, origin=None, first=None):
        """`states` with the declared initial-state functions applied at t0
        (`EvaluationPlan.initial_states`), once per run: not in a continued segment of
        `simulate_segment` (t0 after its tick `origin`) nor, with `first` (a traced flag) false,
        in a host run's later chunk."""
        given = self.given
        if origin is not None:
            first = (t0 == origin) if first is None else first & (t0 == origin)
        if first is None:
            return self.plan.initial_states(t0, states, params, given)
        return jax.lax.cond(first, lambda s: self.plan.initial_states(t0, s, params, given), lambda s: s, states)

    def run_traced(self, t0, tf, states, params, ext, origin=None):
        loop = self.loop
        if self.given:
            states = self.initial_states(t0, states, params, origin)
        carry = loop.init(t0, tf, states, params, ext, origin=origin)
        t0 = t0 if origin is None else origin  # the loop's time base from here on
        if self.mode == "reverse":
            import equinox.internal as eqxi

            # Only the integer leaves are packed: equinox tracks which float leaves are
            # perturbed, and packing them with the state changed the derivative.
            # equinox's "bounded" loop: nested scans, each level checkpointed, at most
            # `max_checkpoints` (the base) steps per level. Its "checkpointed" loop (online
            # treeverse) gave gradients through an enabled subsystem 3e-4 off when a
            # callback closed over a device array, for some checkpoint counts only
            # (tests/simulation/test_autodiff_constants.py); the bounded loop matches
            # forward mode there, compiles faster and peaks lower.
            split = IntegerPack(carry)
            state = eqxi.while_loop(
                lambda st: loop.cond(split.join(st), tf),
                lambda st: split.split(loop.body_flat(split.join(st), t0, tf, params, ext)),
                split.split(carry), max_steps=loop.max_steps, kind="bounded",
                base=self.options.max_checkpoints or 16)
            carry = split.join(state)
        else:
            carry = loop.run(carry, t0, tf, params, ext)
        # Still running means the buffer filled up (or the reverse-mode loop hit max_steps).
        status = jnp.where((carry.status == Status.RUNNING) & loop.recording & (carry.idx + 2 > loop.B),
                           Status.BUFFER_FULL,
                           jnp.where(carry.status == Status.RUNNING, Status.MAX_STEPS, carry.status))
        return carry._replace(status=status)


def get_program(system, plan, states, params, options, record_ports, mode, flat=None) -> Program:
    # Under float32 (jax_enable_x64 off, or `precision_policy("float32")`) the
    # int64 tick counts cannot exist; say so rather than fail deep in a trace.
    require_float64(f"simulating '{system.name}' (time is kept in int64 ticks)")
    leaves, treedef = flat if flat is not None else jax.tree_util.tree_flatten((states, params))
    # Leaves are arrays here (`prepare_inputs`); tracers have shape and dtype too.
    shapes = tuple((a.shape, a.dtype) for a in leaves)
    key = ("program", options, tuple(record_ports), mode, treedef, shapes)
    given = plan.given_initial_states(states) if plan.initial_state_leaves else ()
    if any(given):  # a traced state: set by hand, statically (`EvaluationPlan.given_initial_states`)
        key = key + (given,)
    cache = system._plan_cache
    program = cache.get(key)
    if program is None:
        program = Program(plan, states, options, record_ports, mode, given)
        cache[key] = program
    return program


def compile_count(system) -> int:
    """How many times programs cached on `system` were traced (each trace is a compilation)."""
    return sum(p.trace_count for p in system._plan_cache.values() if isinstance(p, Program))
