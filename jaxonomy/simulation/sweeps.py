"""Runners over many simulations: a sweep of static parameters, a batch split across devices.

- `simulate_static_sweep`: one diagram per grid point, for parameters that
  change the structure (sizes, block choices) and so cannot be batched;
- `simulate_distributed`: `simulate_batch` with the batch split into one chunk
  per device.
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, NamedTuple, Sequence

import jax
import numpy as np

from ..framework.diagram import Diagram
from ..framework.errors import OptionsError, ParameterError, SimulationError
from .batch import BatchSimulationResults, simulate_batch
from .options import SimulatorOptions
from .results import SimulationResults
from .simulator import simulate

__all__ = ["SweepRun", "simulate_static_sweep", "simulate_distributed"]


class SweepRun(NamedTuple):
    """One point of a static sweep: the keyword arguments given to the factory and the run's results."""

    point: dict
    results: SimulationResults


def _grid_points(static_param_grid: dict[str, Sequence], mode: str) -> list[dict]:
    if not isinstance(static_param_grid, dict) or not static_param_grid:
        raise ParameterError("simulate_static_sweep: static_param_grid must be a non-empty dict "
                             "{name: list of values}")
    names = list(static_param_grid)
    values = []
    for name in names:
        v = static_param_grid[name]
        if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
            raise ParameterError(f"simulate_static_sweep: static_param_grid['{name}'] must be a list of values, "
                                 f"got {type(v).__name__}")
        values.append(list(v))
    if mode == "zip":
        lengths = {name: len(v) for name, v in zip(names, values)}
        if len(set(lengths.values())) != 1:
            raise ParameterError(f"simulate_static_sweep: mode='zip' needs lists of one length, got {lengths}; "
                                 "make them equal or use mode='product'")
        rows = zip(*values)
    elif mode == "product":
        rows = itertools.product(*values)
    else:
        raise OptionsError(f"simulate_static_sweep: mode={mode!r} is not known; use 'zip' or 'product'")
    return [dict(zip(names, row)) for row in rows]


def simulate_static_sweep(
    diagram_factory: Callable[..., Any],
    t_span,
    static_param_grid: dict[str, Sequence],
    options: SimulatorOptions | None,
    recorded_signals_factory: Callable[[Any], dict],
    results_options=None,
    mode: str = "zip",
) -> list[SweepRun]:
    """Build and simulate one diagram per point of `static_param_grid`.

    - `static_param_grid`: `{name: [values...]}`; `mode="zip"` pairs the i-th
      values of every list (all of one length), `mode="product"` takes every
      combination (the first name varies slowest);
    - `diagram_factory(**point) -> diagram`, called once per point;
    - `recorded_signals_factory(diagram) -> {name: port}` on that diagram.

    Each diagram is simulated from `diagram.create_context()` with `simulate`;
    a new structure compiles its own program, so a sweep costs one compilation
    per point. Returns a list of `SweepRun(point, results)` in grid order.
    Raises `ParameterError` (empty grid, unequal lengths in zip mode) and
    `OptionsError` (unknown mode) before building anything.

    ```python
    runs = simulate_static_sweep(lambda n: make_chain(n), (0.0, 1.0), {"n": [1, 2, 4]}, None,
                                 lambda d: {"y": d["last"].output_ports[0]})
    finals = [run.results.outputs["y"][-1] for run in runs]
    ```
    """
    points = _grid_points(static_param_grid, mode)
    runs = []
    for point in points:
        diagram = diagram_factory(**point)
        recorded = recorded_signals_factory(diagram)
        results = simulate(diagram, diagram.create_context(), t_span, options=options,
                           results_options=results_options, recorded_signals=recorded)
        runs.append(SweepRun(dict(point), results))
    return runs


def _leading_size(param_batches: dict, initial_states: dict) -> int:
    sizes = {k: int(np.shape(v)[0]) for k, v in {**param_batches, **initial_states}.items() if np.ndim(v) > 0}
    if not sizes:
        raise ParameterError("simulate_distributed needs at least one batched array in param_batches or "
                             "initial_states")
    if len(set(sizes.values())) != 1:
        raise ParameterError(f"simulate_distributed: the leading batch sizes differ: {sizes}; "
                             "give every array the same N")
    return next(iter(sizes.values()))


def _concat(parts: list[BatchSimulationResults], time: np.ndarray) -> BatchSimulationResults:
    def cat(*leaves):
        return np.concatenate([np.asarray(a) for a in leaves], axis=0)

    return BatchSimulationResults(
        time=time,
        outputs={name: cat(*(p.outputs[name] for p in parts)) for name in parts[0].outputs},
        final_time=cat(*(p.final_time for p in parts)),
        final_states=jax.tree_util.tree_map(cat, *(p.final_states for p in parts)),
        num_samples=cat(*(p.num_samples for p in parts)),
        used_vmap=all(p.used_vmap for p in parts),
    )


def simulate_distributed(
    diagram,
    t_span,
    param_batches: dict[str, Any] | None,
    options: SimulatorOptions | None,
    recorded_signals: dict,
    results_options=None,
    devices: Sequence | None = None,
    *,
    initial_states: dict[str, Any] | None = None,
    time_grid: Any = None,
) -> BatchSimulationResults:
    """`simulate_batch` with the N members split evenly across `devices` (default `jax.devices()`).

    Member block k (of size N / len(devices)) runs as one `simulate_batch` under
    `jax.default_device(devices[k])`, so its arrays and its compiled program live
    on that device; the chunks run in threads, one per device, and are joined in
    order into one `BatchSimulationResults` (NumPy arrays). All chunks are
    recorded onto one grid: `time_grid` if given, else the recorded times of
    member 0 from a host run before the chunks start (the grid `simulate_batch`
    takes by default). The results are those of `simulate_batch` on the
    whole batch.

    Arguments are those of `simulate_batch`. Raises `ParameterError` when N is
    not divisible by the number of devices, when batch sizes differ, or when
    `devices` is empty, `TypeError` when `diagram` is not a `Diagram`, and
    `SimulationError` naming the chunk whose runs failed (with `simulate_batch`'s
    message, which numbers members within the chunk).
    """
    if not isinstance(diagram, Diagram):
        raise TypeError(f"simulate_distributed needs a Diagram, got {type(diagram).__name__}; "
                        "add the block to a DiagramBuilder and build it")
    param_batches = dict(param_batches or {})
    initial_states = dict(initial_states or {})
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ParameterError("simulate_distributed: devices is empty; pass None for jax.devices()")
    n = _leading_size(param_batches, initial_states)
    if n % len(devices):
        raise ParameterError(f"simulate_distributed: the batch size N={n} is not divisible by the "
                             f"{len(devices)} devices; pad the batch or choose a divisor of N devices")
    size = n // len(devices)

    def chunk(k: int, grid) -> BatchSimulationResults:
        part = slice(k * size, (k + 1) * size)
        try:
            with jax.default_device(devices[k]):
                return simulate_batch(diagram, t_span, {p: np.asarray(v)[part] for p, v in param_batches.items()},
                                      options=options, recorded_signals=recorded_signals,
                                      initial_states={b: np.asarray(v)[part] for b, v in initial_states.items()},
                                      time_grid=grid, results_options=results_options)
        except SimulationError as error:
            # simulate_batch numbers members within the chunk; say where the chunk starts.
            raise SimulationError(f"simulate_distributed: in the chunk of members {part.start} to {part.stop - 1} "
                                  f"on {devices[k]} (member i there is member {part.start} + i): {error}") from error

    if time_grid is None:
        with jax.default_device(devices[0]):
            grid = _first_member_grid(diagram, t_span, param_batches, initial_states, options, recorded_signals)
    else:
        grid = np.asarray(time_grid, dtype=float)
    if len(devices) == 1:
        parts = [chunk(0, grid)]
    else:
        with ThreadPoolExecutor(max_workers=len(devices)) as pool:
            parts = list(pool.map(lambda k: chunk(k, grid), range(len(devices))))
    return _concat(parts, grid)


def _first_member_grid(diagram, t_span, param_batches, initial_states, options, recorded_signals) -> np.ndarray:
    """The recorded times of member 0, the grid `simulate_batch` records onto by default.

    A host `simulate` of that member: `simulate_batch` finds its default grid with the
    same host program, so this costs one short run and no extra compilation. Fixing
    the grid first lets every device start at once."""
    context = diagram.create_context()
    if param_batches:
        context = context.with_parameters({p: np.asarray(v)[0] for p, v in param_batches.items()})
    for block, values in initial_states.items():
        leaf = context.find_context_with_path(block)
        context = context.with_subcontext(leaf.system_id, leaf.with_continuous_state(np.asarray(values, float)[0]))
    return np.asarray(simulate(diagram, context, t_span, options=options, recorded_signals=recorded_signals).time)
