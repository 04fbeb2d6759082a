"""`chunked_runner`: `simulate_batch` over members in chunks of one shape, for the studies' `batch_runner=`.

One vmapped batch of many thousand members runs slower per member than the same members in chunks
of about a thousand (measured on the damped oscillator, 16,384 members: 1.66 s CPU as one batch,
0.41 s in chunks of 1024; the working set of a chunk stays in cache), and a chunk bounds the memory.

```python
import functools
from jaxonomy.uq import Uniform, sobol_indices
from jaxonomy.uq.batching import chunked_runner
run = chunked_runner(1024, time_grid=[0.0, 10.0])       # only x(T) is needed: record two points
# sobol_indices(diagram, (0.0, 10.0), dists, qoi, n_samples=4096, recorded_signals=rec, batch_runner=run)
```
"""

from __future__ import annotations

import re
from typing import Any, Callable

import jax
import numpy as np

from ..framework.errors import SimulationError

__all__ = ["chunked_runner"]


def chunked_runner(chunk_size: int = 1024, *, time_grid: Any = None, runner: Callable | None = None) -> Callable:
    """A callable with `simulate_batch`'s signature that runs the members `chunk_size` at a time (the last
    chunk padded with copies of its first member, so every chunk has one compiled shape) on `time_grid`
    (default: `simulate_batch`'s) and returns one `BatchSimulationResults` of all members in order.

    `runner` replaces `simulate_batch` for each chunk (e.g. `sharded_simulate_batch`). Members whose
    run fails are named by their index in the whole batch in one `SimulationError` (every chunk runs
    first). Raises `ValueError` for a `chunk_size` below 1."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ValueError(f"chunked_runner: chunk_size must be an integer >= 1, got {chunk_size!r}")
    grid = None if time_grid is None else np.asarray(time_grid, dtype=float)

    def run(diagram, t_span, param_batches=None, options=None, recorded_signals=None, initial_states=None,
            **kwargs):
        from ..simulation.batch import BatchSimulationResults, simulate_batch

        simulate = runner or simulate_batch
        batches = {k: np.asarray(v) for k, v in dict(param_batches or {}).items()}
        states = {k: np.asarray(v) for k, v in dict(initial_states or {}).items()}
        sizes = {len(v) for v in (*batches.values(), *states.values())}
        if len(sizes) != 1:
            raise ValueError(f"chunked_runner: the batches have different lengths {sorted(sizes)}")
        n = sizes.pop()
        size = min(int(chunk_size), n)
        if grid is not None:
            kwargs["time_grid"] = grid
        parts, failed, n_failed = [], [], 0
        for start in range(0, n, size):
            stop = min(start + size, n)

            def cut(v):
                part = v[start:stop]
                return np.concatenate([part, np.repeat(part[:1], size - (stop - start), axis=0)]) \
                    if stop - start < size else part

            extra = dict(kwargs)
            if states:  # passed only when given, so a runner that sets its own initial states can
                extra["initial_states"] = {k: cut(v) for k, v in states.items()}
            try:
                res = simulate(diagram, t_span, param_batches={k: cut(v) for k, v in batches.items()},
                               options=options, recorded_signals=recorded_signals, **extra)
            except SimulationError as exc:
                found = re.findall(r"member (\d+): ([^,;)]+)", str(exc))
                if not found:
                    raise
                failed += [(start + int(i), why) for i, why in found if start + int(i) < n]
                count = re.search(r"(\d+) of \d+ runs", str(exc))
                n_failed += int(count[1]) if count else len(found)
                continue
            keep = stop - start
            parts.append(jax.tree_util.tree_map(lambda a: np.asarray(a)[:keep], (
                res.outputs, res.final_time, res.final_states, res.num_samples)))
            grid_out, vmapped = np.asarray(res.time), bool(res.used_vmap)
        if failed:
            shown = ", ".join(f"member {i}: {why}" for i, why in failed[:10])
            raise SimulationError(f"{n_failed} of {n} runs failed ({shown}); adjust their parameters or raise "
                                  "SimulatorOptions(max_steps=...)")
        outputs, final_time, final_states, num_samples = jax.tree_util.tree_map(
            lambda *a: np.concatenate(a), *parts)
        return BatchSimulationResults(time=grid_out, outputs=outputs, final_time=final_time,
                                      final_states=final_states, num_samples=num_samples, used_vmap=vmapped)

    return run
