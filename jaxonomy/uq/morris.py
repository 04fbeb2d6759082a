"""Morris elementary-effects screening (Morris 1991), with effects computed in the unit cube.

Each of `r` trajectories starts at a random grid point of the `levels`-level
grid of [0, 1]^k and moves each factor once, in a random order, by
delta = levels / (2 (levels - 1)) up or down. A factor's elementary effect is
the QoI change over its signed step in the unit cube; `mu_star` is the mean
of their absolute values, `sigma` their standard deviation (ddof=1, as
SALib's `SALib.analyze.morris`), `mu` their mean.

Unit-cube points map to parameter values through each distribution's ppf.
A distribution with a finite ppf at 0 and 1 (Uniform, Triangular, Beta)
takes the grid points as they are; one with an unbounded support takes the
midpoints (x (levels - 1) + 0.5) / levels of the levels' strata instead.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ._evaluate import evaluate_qoi
from ._unit import check_dists, check_n
from .distributions import as_key, host_rng

__all__ = ["morris_sample", "morris_screening", "morris_unit_trajectories"]


def _check_levels(levels: Any, who: str) -> int:
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 4 or levels % 2:
        raise ValueError(f"{who}: levels must be an even integer >= 4, got {levels!r}")
    return int(levels)


def _check_scalar(dists: dict, who: str) -> None:
    for name, d in dists.items():
        if d.joint or not d.has_ppf:
            raise ValueError(f"{who}: distributions['{name}'] ({type(d).__name__}) must be a scalar continuous "
                             "distribution with a ppf; Morris moves each factor along its own axis")


def morris_unit_trajectories(k: int, r: int, levels: int, key: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(X, deltas, perm_order)`: X (r, k + 1, k) trajectory points in the unit cube, deltas (r, k) the
    signed step of each factor, perm_order (r, k) the order in which the factors move."""
    delta = levels / (2.0 * (levels - 1))
    rng = host_rng(key)
    # Base points on the grid {0, 1/(p-1), ..., 1 - delta} so that base + delta stays in [0, 1].
    base = rng.integers(0, levels // 2, (r, k)) / (levels - 1)
    signs = np.where(rng.random((r, k)) < 0.5, 1.0, -1.0)
    perms = rng.permuted(np.tile(np.arange(k), (r, 1)), axis=1)
    x = np.empty((r, k + 1, k))
    x[:, 0] = base + np.where(signs < 0, delta, 0.0)
    for j in range(k):
        x[:, j + 1] = x[:, j]
        rows = np.arange(r)
        x[rows, j + 1, perms[:, j]] += signs[rows, perms[:, j]] * delta
    return x, signs * delta, perms


def _to_values(dists: dict, x: np.ndarray, levels: int) -> dict:
    out = {}
    for i, (name, d) in enumerate(dists.items()):
        u = x[:, i]
        ends = np.asarray(d.ppf(np.array([0.0, 1.0])), dtype=float)
        if not np.all(np.isfinite(ends)):
            u = (u * (levels - 1) + 0.5) / levels
        out[name] = np.asarray(d.ppf(u), dtype=float)
    return out


def morris_sample(dists: dict, r: int, levels: int, key: Any) -> tuple[dict, np.ndarray, np.ndarray]:
    """`(sample_dict, deltas, perm_order)`: r (k + 1) rows, trajectory after trajectory, with the signed
    unit-cube steps (r, k) and the factor order (r, k) of `morris_unit_trajectories`."""
    who = "morris_sample"
    dists = check_dists(dists, who)
    _check_scalar(dists, who)
    r = check_n(r, who, "r", minimum=2)
    levels = _check_levels(levels, who)
    x, deltas, perms = morris_unit_trajectories(len(dists), r, levels, key)
    return _to_values(dists, x.reshape(-1, len(dists)), levels), deltas, perms


def morris_screening(diagram: Any, t_span: Any, distributions: dict, qoi_fn: Callable, n_trajectories: int = 10,
                     levels: int = 4, options: Any = None, recorded_signals: dict | None = None, key: Any = None,
                     fused: bool = True, *, batch_runner: Callable | None = None) -> dict:
    """Morris screening of `qoi_fn` (modes as `sobol_indices`).

    Returns `{name: {"mu_star", "sigma", "mu"}}` (floats). `fused=True` runs all r (k + 1) points as one
    batch, `fused=False` one batch per trajectory, with the same results. Raises `ValueError` for odd or
    small `levels`, fewer than 2 trajectories, or a joint/discrete distribution. `batch_runner` replaces
    `simulate_batch` (same signature), e.g. `jaxonomy.uq.sharding.sharded_simulate_batch`."""
    who = "morris_screening"
    dists = check_dists(distributions, who)
    _check_scalar(dists, who)
    r = check_n(n_trajectories, who, "n_trajectories", minimum=2)
    levels = _check_levels(levels, who)
    k = len(dists)
    x, deltas, perms = morris_unit_trajectories(k, r, levels, as_key(key, f"{who}: key"))
    samples = _to_values(dists, x.reshape(-1, k), levels)
    if fused:
        y = evaluate_qoi(diagram, t_span, qoi_fn, samples, options, recorded_signals, who, batch_runner)
        y = y.reshape(r, k + 1)
    else:
        y = np.stack([evaluate_qoi(diagram, t_span, qoi_fn, {n: v[t * (k + 1):(t + 1) * (k + 1)]
                                                              for n, v in samples.items()},
                                   options, recorded_signals, who, batch_runner) for t in range(r)])
    effects = np.empty((r, k))
    rows = np.arange(r)
    for j in range(k):
        i = perms[:, j]
        effects[rows, i] = (y[:, j + 1] - y[:, j]) / deltas[rows, i]
    return {name: {"mu_star": float(np.mean(np.abs(effects[:, i]))), "sigma": float(np.std(effects[:, i], ddof=1)),
                   "mu": float(np.mean(effects[:, i]))} for i, name in enumerate(dists)}
