"""Uncertainty propagation over time: per-signal mean, std and percentiles from a chunked `simulate_batch`.

The members run in chunks of `chunk_size` (the last chunk is padded with
copies of a member so that every chunk has one shape: one compilation).
Means and variances are merged chunk by chunk (Chan et al.'s parallel
update), so memory holds one chunk plus the kept members for the
percentiles: all of them up to `max_kept`, beyond that a uniform random
subset of `max_kept` members (reservoir sampling), which the result says.

A member whose run fails (step budget, non-finite state, ...) or whose
recorded signals are not finite is reported in `failures` by its sample
index with the reason, and left out of the statistics; it is never dropped
silently (`n_failed` counts them, and `raise_on_failure=True` raises).
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Callable

import numpy as np

from ..framework.errors import SimulationError
from ._evaluate import sample_size
from ._unit import check_dists, check_n
from .distributions import as_key, host_rng
from .quasi_mc import quasi_monte_carlo
from .sampling import latin_hypercube_sample, sample_parameters

__all__ = ["PropagationResult", "propagate_uncertainty", "draw_samples"]

_SAMPLERS = {"iid": sample_parameters, "lhs": latin_hypercube_sample}


def draw_samples(dists: dict, n: int, key: Any, sampler: str, who: str) -> dict:
    """A sample dict from one of the samplers by name: "iid", "lhs", "sobol" or "halton"."""
    if sampler in _SAMPLERS:
        return _SAMPLERS[sampler](dists, n, key)
    if sampler in ("sobol", "halton"):
        seed = int(host_rng(key).integers(2**31 - 1))
        return quasi_monte_carlo(dists, n, seed=seed, sequence=sampler)
    raise ValueError(f"{who}: sampler must be 'iid', 'lhs', 'sobol' or 'halton', got {sampler!r}")


@dataclasses.dataclass(frozen=True)
class PropagationResult:
    """Statistics over the successful members, on the common grid `time` (T,).

    `mean[s]`, `std[s]` have shape (T, ...) per signal; `percentiles[s]` has shape (P, T, ...) for the
    levels in `percentile_levels`. `failures` maps sample index -> reason. `samples` is the parameter
    sample dict that ran; `exact_percentiles` is False when they come from a random subset of
    `max_kept` members."""

    time: np.ndarray
    mean: dict
    std: dict
    percentiles: dict
    percentile_levels: tuple
    n_samples: int
    n_failed: int
    failures: dict
    samples: dict
    exact_percentiles: bool
    n_chunks: int

    @property
    def n_succeeded(self) -> int:
        return self.n_samples - self.n_failed


class _Moments:
    """Running count, mean and sum of squared deviations (Chan et al. 1979), merged per chunk."""

    def __init__(self):
        self.n, self.mean, self.m2 = 0, None, None

    def add(self, x: np.ndarray) -> None:
        if x.shape[0] == 0:
            return
        nb, mb = x.shape[0], x.mean(axis=0)
        m2b = ((x - mb) ** 2).sum(axis=0)
        if self.n == 0:
            self.n, self.mean, self.m2 = nb, mb, m2b
            return
        n = self.n + nb
        d = mb - self.mean
        self.mean = self.mean + d * (nb / n)
        self.m2 = self.m2 + m2b + d ** 2 * (self.n * nb / n)
        self.n = n


def _run_chunk(diagram, t_span, chunk: dict, options, recorded_signals, grid, simulate_batch):
    """(outputs {name: (n, T, ...)}, {local index: reason}); a failing chunk is rerun member by member."""
    try:
        res = simulate_batch(diagram, t_span, param_batches=chunk, options=options,
                             recorded_signals=recorded_signals, time_grid=grid)
        return res.outputs, {}
    except SimulationError:
        pass
    n = sample_size(chunk, "propagate_uncertainty")
    outputs, failures = None, {}
    for i in range(n):
        try:
            one = simulate_batch(diagram, t_span, param_batches={k: np.asarray(v)[i:i + 1] for k, v in chunk.items()},
                                 options=options, recorded_signals=recorded_signals, time_grid=grid)
        except SimulationError as error:
            found = re.search(r"member 0: (.*)\); adjust", str(error))
            failures[i] = found.group(1) if found else str(error)
            one = None
        if outputs is None and one is not None:
            outputs = {k: np.full((n,) + v.shape[1:], np.nan) for k, v in one.outputs.items()}
        if one is not None:
            for k, v in one.outputs.items():
                outputs[k][i] = v[0]
    if outputs is None:
        outputs = {}
    return outputs, failures


def propagate_uncertainty(diagram: Any, t_span: Any, distributions: dict | None = None, n_samples: int = 256,
                          recorded_signals: dict | None = None, *, samples: dict | None = None,
                          sampler: str = "lhs", key: Any = None, options: Any = None,
                          time_grid: Any = None, chunk_size: int = 1024,
                          percentiles: tuple = (5.0, 50.0, 95.0), max_kept: int = 20000,
                          raise_on_failure: bool = False,
                          batch_runner: Callable | None = None) -> PropagationResult:
    """Run `diagram` for `n_samples` draws of `distributions` (or the given `samples` dict) and return
    per-signal statistics over time.

    - `sampler`: "lhs" (default), "iid", "sobol" or "halton"; `key` seeds it (None: PRNGKey(0)).
    - `time_grid`: the common output grid; default 201 points over `t_span`.
    - `chunk_size`: members per `simulate_batch` call (memory: about chunk_size * T values per signal).
    - `percentiles`: levels in [0, 100]; exact over all successful members when at most `max_kept`.
    - `batch_runner`: a callable with `simulate_batch`'s signature (default `simulate_batch`; e.g.
      `jaxonomy.uq.sharding.sharded_simulate_batch` to spread each chunk over local devices).

    Raises `ValueError` naming the bad argument, and `SimulationError` listing the failed members
    when `raise_on_failure=True`.
    """
    from ..simulation.batch import simulate_batch

    who = "propagate_uncertainty"
    if not recorded_signals:
        raise ValueError(f"{who}: recorded_signals={{name: port}} is needed: the statistics are of signals")
    if samples is None:
        dists = check_dists(distributions, who)
        n = check_n(n_samples, who, "n_samples")
        samples = draw_samples(dists, n, as_key(key, f"{who}: key"), sampler, who)
    else:
        if distributions is not None:
            raise ValueError(f"{who}: give distributions or samples, not both")
        if not isinstance(samples, dict) or not samples:
            raise ValueError(f"{who}: samples must be a non-empty sample dict {{param_path: (N,) array}}")
        samples = {k: np.asarray(v) for k, v in samples.items()}
        n = sample_size(samples, who)
    chunk_size = check_n(chunk_size, who, "chunk_size")
    max_kept = check_n(max_kept, who, "max_kept")
    levels = tuple(float(q) for q in percentiles)
    if any(not 0.0 <= q <= 100.0 for q in levels):
        raise ValueError(f"{who}: percentiles must be in [0, 100], got {percentiles!r}")
    t0, tf = (float(t) for t in t_span)
    grid = np.linspace(t0, tf, 201) if time_grid is None else np.asarray(time_grid, dtype=float)
    run = batch_runner or simulate_batch
    size = min(chunk_size, n)

    moments: dict[str, _Moments] = {}
    kept: dict[str, np.ndarray] = {}
    kept_n, seen = 0, 0
    rng = np.random.default_rng(0)
    failures: dict[int, str] = {}
    n_chunks = 0
    for start in range(0, n, size):
        stop = min(start + size, n)
        chunk = {k: v[start:stop] for k, v in samples.items()}
        if stop - start < size:  # pad to one shape: no second compilation
            pad = size - (stop - start)
            chunk = {k: np.concatenate([v, np.repeat(v[:1], pad, axis=0)]) for k, v in chunk.items()}
        outputs, fails = _run_chunk(diagram, t_span, chunk, options, recorded_signals, grid, run)
        n_chunks += 1
        m = stop - start
        ok = np.ones(m, dtype=bool)
        for i, reason in fails.items():
            if i < m:
                failures[start + i] = reason
                ok[i] = False
        for name, values in outputs.items():
            finite = np.all(np.isfinite(values[:m].reshape(m, -1)), axis=1)
            for i in np.nonzero(ok & ~finite)[0]:
                failures[start + int(i)] = f"non-finite values in signal '{name}'"
            ok &= finite
        good = np.nonzero(ok)[0]
        for name, values in outputs.items():
            moments.setdefault(name, _Moments()).add(values[good])
        # Reservoir of at most max_kept members for the percentiles (Algorithm R).
        for name, values in outputs.items():
            if name not in kept:
                kept[name] = np.empty((min(max_kept, n),) + values.shape[1:])
        for j in good:
            seen += 1
            if kept_n < max_kept:
                slot, kept_n = kept_n, kept_n + 1
            else:
                slot = int(rng.integers(seen))
                if slot >= max_kept:
                    continue
            for name, values in outputs.items():
                kept[name][slot] = values[j]
    if failures and (raise_on_failure or kept_n == 0):
        shown = ", ".join(f"sample {i}: {r}" for i, r in sorted(failures.items())[:10])
        raise SimulationError(f"{who}: {len(failures)} of {n} runs failed ({shown}); adjust the distributions "
                              "or raise SimulatorOptions(max_steps=...)")
    names = list(kept)
    mean = {k: moments[k].mean for k in names}
    std = {k: np.sqrt(moments[k].m2 / moments[k].n) for k in names}
    pct = {k: np.percentile(kept[k][:kept_n], levels, axis=0) for k in names} if kept_n else {}
    return PropagationResult(time=grid, mean=mean, std=std, percentiles=pct, percentile_levels=levels,
                             n_samples=n, n_failed=len(failures), failures=dict(sorted(failures.items())),
                             samples=samples, exact_percentiles=seen <= max_kept, n_chunks=n_chunks)
