"""`simulate_batch`: many runs of one diagram in one compiled, vmapped program."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.compiling import engine_jit
from ..framework.errors import OptionsError, ParameterError, SimulationError
from .carry import Status
from .errors import remap_errors
from .host_inputs import _resolve_recorded, prepare_inputs
from .options import SimulatorOptions
from .program import get_program
from .results import ResultsOptions

__all__ = ["simulate_batch", "BatchSimulationResults"]

_STATUS_NAMES = {
    Status.MAX_STEPS: "step budget (max_steps) exhausted",
    Status.MAX_MAJOR: "max_major_steps exhausted",
    Status.NONFINITE: "non-finite state",
    Status.STEP_TOO_SMALL: "step size underflow",
    Status.ZENO: "Zeno behaviour",
}


class BatchSimulationResults(NamedTuple):
    """Outputs of a batch: `outputs[name]` has shape (N, T, ...) on the common grid `time` (T,).

    Each run's signals are interpolated linearly between its own solver steps
    onto `time` (the recorded times of a host `simulate` of member 0 unless
    `time_grid` was given). `num_samples` counts each run's recorded rows (its
    steps, with two rows at an event); `final_states` holds each leaf's final
    state, batched along axis 0.
    """

    time: np.ndarray
    outputs: dict
    final_time: np.ndarray
    final_states: Any
    num_samples: np.ndarray
    used_vmap: bool = True

    def mean(self, signal: str) -> np.ndarray:
        return self.outputs[signal].mean(axis=0)

    def std(self, signal: str) -> np.ndarray:
        return self.outputs[signal].std(axis=0)

    def percentile(self, signal: str, q) -> np.ndarray:
        return np.percentile(self.outputs[signal], q, axis=0)


def _batch_size(param_batches: dict, initial_states: dict) -> int:
    sizes = {k: int(np.shape(v)[0]) for k, v in {**param_batches, **initial_states}.items() if np.ndim(v) > 0}
    if not sizes:
        raise ParameterError("simulate_batch needs at least one batched array in param_batches or initial_states")
    if len(set(sizes.values())) != 1:
        raise ParameterError(f"simulate_batch: the leading batch sizes differ: {sizes}; give every array the same N")
    return next(iter(sizes.values()))


@remap_errors
def simulate_batch(
    diagram,
    t_span,
    param_batches: dict[str, Any] | None = None,
    options: SimulatorOptions | None = None,
    recorded_signals: dict | None = None,
    initial_states: dict[str, Any] | None = None,
    time_grid: Any = None,
    results_options=None,
) -> BatchSimulationResults:
    """Simulate `diagram` once per batch member, all members in one `jax.vmap`.

    - `param_batches`: `{"block.param": array of shape (N, ...)}` (dot paths as
      in `Diagram.list_parameters`).
    - `initial_states`: `{"block": array (N, ...)}` replaces that block's
      continuous initial state per member.
    - `time_grid`: optional common output grid (non-decreasing); default: the
      recorded times of member 0 (a host `simulate` of it, run first). Each member's
      signals are interpolated linearly between its own steps onto the grid while
      the batch runs; grid points outside [t0, tf] take the end values.
      `SimulatorOptions.buffer_length` does not apply: the batch keeps no rows.
    - `results_options`: a `ResultsOptions` (`max_results_interval` caps the step
      sizes; `fixed_results_interval` gives the output grid, like `time_grid`).

    Raises `ParameterError` for unknown paths or mismatched sizes and
    `SimulationError` naming the members whose run failed (budget, NaN, ...).
    """
    options = options or SimulatorOptions()
    if results_options is not None:
        options, time_grid = _apply_results_options(results_options, options, time_grid, t_span)
    if not options.enable_tracing and not jax.config.jax_disable_jit:
        with jax.disable_jit():  # the same program, run op by op (SimulatorOptions.enable_tracing)
            return simulate_batch(diagram, t_span, param_batches, options, recorded_signals, initial_states,
                                  time_grid)
    param_batches = dict(param_batches or {})
    initial_states = dict(initial_states or {})
    if not recorded_signals:
        raise ParameterError("simulate_batch needs recorded_signals={name: port}: the batch returns time series")
    n = _batch_size(param_batches, initial_states)
    context = diagram.create_context()
    plan, t0, tf, states, params, ext = prepare_inputs(diagram, context, t_span)
    names, ports = _resolve_recorded(plan, recorded_signals)

    param_slots, batched_params = [], []
    for path, values in param_batches.items():
        leaf, pname = diagram.resolve_parameter_path(path) if hasattr(diagram, "resolve_parameter_path") else (
            diagram, path.rpartition(".")[2])
        i = plan.index[leaf.system_id]
        ref = params[i][pname]
        arr = _batch_array(values, _member_dtype(ref, values))
        if arr.shape[1:] != jnp.shape(ref):
            raise ParameterError(
                f"simulate_batch: '{path}' has shape {jnp.shape(ref)} per member, got {arr.shape[1:]} after the batch axis"
            )
        param_slots.append((i, pname))
        batched_params.append(arr)
    state_slots, batched_states = [], []
    for block_name, values in initial_states.items():
        leaf = diagram.find_system_with_path(block_name) if hasattr(diagram, "find_system_with_path") else diagram
        i = plan.index[leaf.system_id]
        ref = states[i].continuous_state
        if ref is None:
            raise ParameterError(f"simulate_batch: block '{block_name}' has no continuous state to batch")
        arr = _batch_array(values, np.float64)
        if arr.shape[1:] != jnp.shape(ref):
            raise ParameterError(
                f"simulate_batch: initial state of '{block_name}' has shape {jnp.shape(ref)}, got {arr.shape[1:]}"
            )
        state_slots.append(i)
        batched_states.append(arr)

    if time_grid is None:
        grid = _member0_times(diagram, plan, t0, tf, states, params, ext, options, ports, tuple(param_slots),
                              tuple(state_slots), batched_params, batched_states)
    else:
        grid = _checked_grid(time_grid)
    # The batch program records onto the grid as it steps (`_runner`): it keeps no rows of
    # its own, so `buffer_length` does not apply, and one program serves every run length.
    program = get_program(diagram, plan, states, params, options.replace(buffer_length=_NO_ROWS), ports, "batch")
    runner = _runner(program, tuple(param_slots), tuple(state_slots), n >= _MANY_MEMBERS)
    out = runner(t0, tf, states, params, ext, tuple(batched_params), tuple(batched_states), _padded(grid))
    status = np.asarray(out["status"])
    failed = np.nonzero((status != Status.DONE) & (status != Status.TERMINAL))[0]
    if failed.size:
        detail = ", ".join(f"member {k}: {_STATUS_NAMES.get(int(status[k]), int(status[k]))}" for k in failed[:10])
        raise SimulationError(
            f"simulate_batch: {failed.size} of {n} runs did not reach t_end ({detail}); "
            "adjust their parameters or raise SimulatorOptions(max_steps=...)"
        )
    # Writable arrays, as NumPy users expect (`np.asarray` alone is a read-only view).
    outputs = {name: np.asarray(sig)[:, :grid.size].copy() for name, sig in zip(names, out["signals"])}
    return BatchSimulationResults(time=grid, outputs=outputs, final_time=np.asarray(out["t"]),
                                  final_states=out["states"], num_samples=np.asarray(out["rows"]))


def _apply_results_options(results_options, options, time_grid, t_span):
    """(options, time_grid) with a `ResultsOptions` applied: `max_results_interval`
    caps the step sizes, `fixed_results_interval` is the output grid."""
    if not isinstance(results_options, ResultsOptions):
        raise OptionsError(
            f"simulate_batch(results_options=...) needs a ResultsOptions, got {type(results_options).__name__}")
    options = results_options.simulator_options(options)
    h = results_options.fixed_results_interval
    if h is not None:
        if time_grid is not None:
            raise OptionsError("simulate_batch: pass either time_grid or ResultsOptions(fixed_results_interval=...), "
                               "not both")
        t0, tf = (float(t) for t in t_span)
        time_grid = t0 + h * np.arange(int(np.floor((tf - t0) / h * (1 + 1e-12))) + 1)
    return options, time_grid


def _member_dtype(ref, values) -> np.dtype:
    """The dtype of a batch of new values for a parameter that holds `ref`: promoted with it as
    `with_parameter` promotes one value (`framework/parameter_dtypes.py`), never narrowed, so
    `Gain(2)` swept over [0.5, 1.5] runs 0.5 and 1.5. A list of Python numbers counts as weakly
    typed (a float32 parameter stays float32), an array by its dtype."""
    from ..framework.parameter_dtypes import parameter_type, promoted_type

    rank = {bool: 0, int: 1, float: 2, complex: 3}
    if isinstance(values, (list, tuple)) and values and all(type(v) in rank for v in values):
        sample = max(values, key=lambda v: rank[type(v)])  # the widest Python number stands for all
    else:
        sample = values if hasattr(values, "dtype") else np.asarray(values)
    return promoted_type(parameter_type(ref), sample)[0]


def _batch_array(values, dtype):
    """A `jax.Array` keeps its placement (e.g. a batch sharded over local devices by
    `jaxonomy.uq.sharding`, which the compiled program then runs in place); anything
    else is a NumPy array, which the compiled call puts on the default device (some
    0.25 ms less than `jnp.asarray` first)."""
    if isinstance(values, jax.Array):
        return values.astype(dtype)
    return np.asarray(values, dtype=dtype)


def _member_inputs(param_slots, state_slots, states, params, pvals, svals):
    """One member's (states, params): the template with its batched values put in."""
    params = list(dict(p) for p in params)
    for (i, name), value in zip(param_slots, pvals):
        params[i][name] = value
    states = list(states)
    for i, value in zip(state_slots, svals):
        states[i] = states[i].with_continuous_state(value)
    return tuple(states), tuple(params)


def _member0_times(diagram, plan, t0, tf, states, params, ext, options, ports, param_slots, state_slots,
                   batched_params, batched_states) -> np.ndarray:
    """The default grid: the recorded times of a host run of member 0 (the program
    `simulate` runs; some 0.1-0.4 ms once compiled, bench/README.md). Member 0's
    own steps in the batch are the same up to rounding. A run that fails here fails
    in the batch too, which then names the member."""
    states0, params0 = _member_inputs(param_slots, state_slots, states, params,
                                      tuple(np.asarray(v)[0] for v in batched_params),
                                      tuple(np.asarray(v)[0] for v in batched_states))
    program = get_program(diagram, plan, states0, params0, options, ports, "host")
    leaves, tree = jax.tree_util.tree_flatten((states0, params0, ext))
    run, blank = program.host_entry(tree, t0, tf, None, leaves)
    out = run(t0, tf, None, blank, *leaves)
    host = np.asarray(out)
    layout = program.out
    times = [layout.buffers(host, layout.rows(host))[0].copy()]
    for _ in range(10_000):  # a long run comes back in chunks (`host_run.py`)
        if layout.status(host) != Status.RUNNING:
            break
        out = run(t0, tf, None, out, *leaves)
        host = np.asarray(out)
        times.append(layout.buffers(host, layout.rows(host))[0].copy())
    return times[0] if len(times) == 1 else np.concatenate(times)


def _checked_grid(time_grid) -> np.ndarray:
    grid = np.array(time_grid, dtype=float).reshape(-1)
    if grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(np.diff(grid) < 0):
        raise ParameterError("simulate_batch: time_grid must be a non-empty, non-decreasing sequence of finite "
                             "times; sort it (np.sort) or give ResultsOptions(fixed_results_interval=...)")
    return grid


# The batch program's `buffer_length`: the loop's own buffers hold only the first row.
_NO_ROWS = 2


def _window(size: int) -> int:
    """Grid points written per member and iteration (`_GridRecord.write`) for a padded grid
    of `size` points (a power of two): 2 up to 256 (a member's steps rarely span more),
    then more for grids much denser than the steps, at most 32 (always below `size`).
    A step that spans more waits (`_GridRecord.pending`)."""
    return int(min(32, max(2, 1 << ((size - 1) // 128).bit_length())))


def _padded(grid: np.ndarray) -> np.ndarray:
    """The grid padded with +inf to a power of two (at least 16), plus one window so a
    window written at any grid index stays inside: programs are compiled per padded
    length, so nearby lengths share one. Padding points are past every run's end;
    their columns are cut off on the host."""
    size = max(16, 1 << (grid.size - 1).bit_length())
    return np.concatenate([grid, np.full(size - grid.size + _window(size), np.inf)])


def _window_of(length: int) -> int:
    """`_window` of the size a padded grid of `length` points was padded to."""
    return _window(1 << (length.bit_length() - 1))


class _GridRecord(NamedTuple):
    """Each member's recording on the grid, between its rows `left` and `right` (t, y):
    the grid points in [t_left, t_right) take the linear interpolation between the two,
    as a resampling of the recorded steps would (the rows that bracket them). `at` is
    the first grid index not yet written; columns at or past it hold scratch values,
    overwritten later. `after` is the row that becomes the next left one: `right`
    itself, or the row after the reset when `right` is the one before an event (both
    at the event time). `rows` counts the recorded rows."""

    at: jax.Array
    left: tuple
    right: tuple
    after: tuple
    out: tuple
    rows: jax.Array

    def write(self, grid, width: int) -> _GridRecord:
        """Write `width` grid points from `at` whole (no read of the output), and move `at`
        past those that were due."""
        t_left, y_left = self.left
        t_right, y_right = self.right
        span = t_right - t_left
        idx = self.at[:, None] + jnp.arange(width)
        g = grid[idx]
        w = jnp.clip((g - t_left[:, None]) / jnp.where(span > 0, span, 1.0)[:, None], 0.0, 1.0)
        out = []
        for o, y0, y1 in zip(self.out, y_left, y_right):
            wk = w.reshape(w.shape + (1,) * (y0.ndim - 1)).astype(o.dtype)
            vals = y0[:, None] + wk * (y1 - y0)[:, None]
            out.append(jax.vmap(lambda oi, vi, ai: jax.lax.dynamic_update_slice(oi, vi, (ai,) + (0,) * (oi.ndim - 1)))(
                o, vals, self.at))
        due = jnp.sum(g < t_right[:, None], axis=1)
        return self._replace(at=self.at + due, out=tuple(out))

    def pending(self, grid) -> jax.Array:
        """Per member: grid points of the current segment still to write."""
        return grid[self.at] < self.right[0]

    def take(self, c, valid, two_rows: bool) -> _GridRecord:
        """Where `valid`, the rows the loop staged in `c` start the next segment."""
        def pick(new, old):
            return jnp.where(valid.reshape(valid.shape + (1,) * (old.ndim - 1)), new.astype(old.dtype), old)

        def row(k):
            return c.pend_t[:, k], tuple(p[:, k] for p in c.pend_y)

        first = row(0)
        after = first
        if two_rows:  # the row after an event's reset, where there is one
            reset = c.pend_n >= 2
            after = jax.tree_util.tree_map(
                lambda b, a: jnp.where(reset.reshape(reset.shape + (1,) * (a.ndim - 1)), b, a), row(1), first)
        return self._replace(left=jax.tree_util.tree_map(pick, self.after, self.left),
                             right=jax.tree_util.tree_map(pick, first, self.right),
                             after=jax.tree_util.tree_map(pick, after, self.after),
                             rows=self.rows + c.pend_n)

    def finish(self, grid, width: int) -> tuple:
        """The outputs once the runs ended: the last segments written, then the grid
        points at or past a run's last row (short of the padding) given its last value."""
        rec = jax.lax.while_loop(lambda r: jnp.any(r.pending(grid)), lambda r: r.write(grid, width), self)
        last = rec.after
        rec = rec._replace(left=last, right=(jnp.full_like(last[0], jnp.inf), last[1]))
        rec = jax.lax.while_loop(lambda r: jnp.any(r.pending(grid)), lambda r: r.write(grid, width), rec)
        return rec.out


# From this many members on, the batch program is compiled with XLA's default CPU options
# (`_runner`); smaller batches (an MCP sweep's 8) compile faster with the engine's.
_MANY_MEMBERS = 64


def _runner(program, param_slots: tuple, state_slots: tuple, many: bool):
    """The compiled batch program for one set of batched parameter/state slots.

    Not `vmap` of the whole loop: a batched while loop selects between old and new
    carry for every member on every iteration. Here one loop applies the vmapped
    body to the carry (members that cannot go on keep theirs by a select) and
    writes each member's latest segment onto the common grid (`_GridRecord`): no
    per-step buffers, no resampling afterwards, and the output is (N, grid, ...)
    per signal. A member whose last step spans more grid points than one
    iteration writes waits for the next before it steps again.

    `many`: compiled with XLA's default CPU options rather than `engine_jit`'s, whose
    fusion emitters off made the 1000-member batch 1.4x slower to run (and 8 members
    0.4 s faster to compile; bench/README.md).
    """
    key = ("batch_runner", param_slots, state_slots, many)
    fn = program.__dict__.get(key)
    if fn is not None:
        return fn
    loop = program.loop
    two_rows = bool(loop.codes.size)
    # Declared initial-state functions run per member at t0; each member's state is compared with the
    # block's default in the program, as `simulate` (and `_member0_times`' host run) compares it.
    def initial(t0, s, p):
        return program.initial_states(t0, s, p) if program.given else s
  # only an event stages two rows in one iteration

    def batched(t0, tf, states, params, ext, pvals, svals, grid):
        program.trace_count += 1
        width = _window_of(grid.shape[0])
        per_member = jax.vmap(lambda s, p, pv, sv: _member_inputs(param_slots, state_slots, s, p, pv, sv),
                              in_axes=(None, None, 0, 0))
        b_states, b_params = per_member(states, params, pvals, svals)
        carry = jax.vmap(lambda s, p: loop.init(t0, tf, initial(t0, s, p), p, ext))(b_states, b_params)
        # The first row is in the loop's (two-row) buffers: it starts the grid record, and
        # the loop then never advances `idx`, so its buffers are never needed again.
        dtypes = tuple(_out_dtype(b.dtype) for b in carry.buf_y)
        first = (carry.buf_t[:, 0], tuple(b[:, 0].astype(d) for b, d in zip(carry.buf_y, dtypes)))
        out = tuple(jnp.zeros((y.shape[0], grid.shape[0]) + y.shape[1:], y.dtype) for y in first[1])
        rec = _GridRecord(at=jnp.zeros_like(carry.idx), left=first, right=first, after=first, out=out,
                          rows=carry.idx)
        carry = carry._replace(buf_t=None, buf_y=None, idx=jnp.zeros_like(carry.idx))
        go_of = jax.vmap(lambda c: loop.cond(c, tf))
        # Every member enters an iteration with an empty stage: `pend_n` goes in as one
        # unbatched 0, so the loop stages its rows at a fixed index (no scatter per member).
        axes = carry._replace(**{f: (None if f == "pend_n" else 0) for f in carry._fields})
        # The parameters go in as the template and the batched values only, so the unbatched
        # ones stay scalars in the step.
        def member_step(c, pv):
            return loop.body(c, t0, tf, _member_inputs(param_slots, (), states, params, pv, ())[1], ext)

        vstep = jax.vmap(member_step, in_axes=(axes, 0))

        def step(c):
            return vstep(c._replace(pend_n=jnp.zeros((), c.pend_n.dtype)), pvals)

        def keep_where(active, new, old):
            def keep(a, b):
                return jnp.where(active.reshape(active.shape + (1,) * (a.ndim - 1)), a, b)

            return jax.tree_util.tree_map(keep, new, old)

        def body(state):
            c, rec = state
            rec = rec.write(grid, width)
            stepping = go_of(c) & ~rec.pending(grid)
            # The step runs as a loop of one iteration: XLA's CPU runtime then executes the body as
            # a short chain of calls rather than one graph of many independent kernels, which it
            # spreads over its thread pool at a hand-off each (1.6x the CPU time, bench/README.md).
            # A member that does not step keeps its carry and stages no rows.
            c, _ = jax.lax.while_loop(lambda s: s[1] == 0,
                                      lambda s: (keep_where(stepping, step(s[0]), s[0]), 1), (c, 0))
            rec = rec.take(c, c.pend_n >= 1, two_rows)
            return c._replace(pend_n=jnp.zeros_like(c.pend_n)), rec

        carry, rec = jax.lax.while_loop(lambda st: jnp.any(go_of(st[0])), body, (carry, rec))
        status = jnp.where(carry.status == Status.RUNNING, Status.MAX_STEPS, carry.status)
        return {"signals": rec.finish(grid, width), "rows": rec.rows, "status": status, "t": carry.t,
                "states": jax.vmap(loop.join)(carry.xc, carry.rest)}

    fn = jax.jit(batched) if many else engine_jit(batched)
    program.__dict__[key] = fn
    return fn


def _out_dtype(dtype):
    """Signals are interpolated in their own floating dtype; other signals (integers,
    booleans) in float64."""
    return dtype if jnp.issubdtype(dtype, jnp.inexact) else jnp.float64
