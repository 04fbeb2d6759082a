"""Variance-based (Sobol) sensitivity indices from Saltelli's matrices and Jansen's estimators.

With A and B two independent N-row sample matrices and AB_i A with the
factor i taken from B, and V the variance of f over the 2N rows of A and B:

- first order  S_i  = (V - mean((f(B) - f(AB_i))**2) / 2) / V   (Jansen 1999)
- total order  S_Ti = mean((f(A) - f(AB_i))**2) / 2 / V          (Jansen 1999)

N(d + 2) evaluations in all; `fused=True` (the default) runs them as one
batch. A factor is one entry of the distributions dict (a joint distribution
is one factor). The total-order estimator is SALib's (`SALib.analyze.sobol`);
SALib's first-order estimator is Saltelli 2010's, which differs from Jansen's
by sampling error only.

```python
import numpy as np
from jaxonomy.uq import Uniform, sobol_indices
dists = {"x1": Uniform(0, 1), "x2": Uniform(0, 1)}
res = sobol_indices(None, None, dists, lambda s: s["x1"] + 0.1 * s["x2"], n_samples=256)
assert res["x1"]["first_order"] > res["x2"]["first_order"]
```
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import numpy as np

from ._evaluate import concat_samples, evaluate_qoi
from ._unit import check_dists, check_n, total_dim, unit_to_samples
from .distributions import as_key
from .quasi_mc import sobol_sequence
from .sampling import sample_parameters

__all__ = ["saltelli_sample", "sobol_indices", "jansen_indices"]


def saltelli_sample(dists: dict, n: int, key: Any, *, sampling: str = "iid") -> tuple[dict, dict, list[dict]]:
    """`(A, B, AB_list)`: two independent sample dicts of `n` rows and, per factor i (in dict order),
    A with factor i's column taken from B.

    `sampling="iid"` (the default) draws A and B by `sample_parameters`; `sampling="sobol"` takes
    them from one scrambled Sobol sequence of 2d columns (A the first d, B the last d) through each
    ppf, as SALib's Saltelli sampler does: the estimates converge about as 1/N instead of 1/sqrt(N)
    for smooth functions (take `n` a power of 2)."""
    dists = check_dists(dists, "saltelli_sample", need_unit_map=(sampling == "sobol"))
    n = check_n(n, "saltelli_sample", minimum=2)
    k_a, k_b = jax.random.split(as_key(key))
    if sampling == "iid":
        a = sample_parameters(dists, n, k_a)
        b = sample_parameters(dists, n, k_b)
    elif sampling == "sobol":
        d = total_dim(dists)
        seed = int(jax.random.randint(k_a, (), 0, 2**31 - 1))
        u = sobol_sequence(n, 2 * d, seed=seed)
        a, b = unit_to_samples(dists, u[:, :d]), unit_to_samples(dists, u[:, d:])
    else:
        raise ValueError(f"saltelli_sample: sampling must be 'iid' or 'sobol', got {sampling!r}")
    return a, b, [{**a, name: b[name]} for name in dists]


def jansen_indices(y_a: np.ndarray, y_b: np.ndarray, y_ab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First- and total-order indices (each shape (d,)) from f(A), f(B) (N,) and f(AB_i) stacked (d, N).
    Leading axes before N broadcast (the bootstrap passes (R, N) resamples)."""
    var = np.var(np.concatenate([y_a, y_b], axis=-1), axis=-1)
    var = np.where(var > 0, var, np.nan)
    first = (var[..., None] - 0.5 * np.mean((y_b[..., None, :] - y_ab) ** 2, axis=-1)) / var[..., None]
    total = 0.5 * np.mean((y_a[..., None, :] - y_ab) ** 2, axis=-1) / var[..., None]
    return first, total


def sobol_indices(diagram: Any, t_span: Any, distributions: dict, qoi_fn: Callable, n_samples: int = 1024,
                  options: Any = None, recorded_signals: dict | None = None, key: Any = None, fused: bool = True,
                  n_bootstrap: int | None = None, ci_level: float = 0.95, *, sampling: str = "iid",
                  batch_runner: Callable | None = None) -> dict:
    """First- and total-order Sobol indices of `qoi_fn` for each distribution.

    - `diagram=None`: `qoi_fn(sample_dict)` returns an (N,) array;
    - otherwise each sample dict runs as `simulate_batch(diagram, t_span, param_batches=...,
      options=options, recorded_signals=recorded_signals)` and `qoi_fn(results)` returns (N,).

    Returns `{name: {"first_order": float, "total_order": float}}`, plus `"first_order_ci"` and
    `"total_order_ci"` `(lo, hi)` percentile intervals at `ci_level` from `n_bootstrap` resamples of
    the N rows when `n_bootstrap` is given. `key=None` means `PRNGKey(0)`. `sampling` is
    `saltelli_sample`'s: "iid" (the contract's) or "sobol" (quasi-random A and B, far smaller
    error at the same N; the bootstrap intervals then overstate it). `batch_runner` replaces
    `simulate_batch` (same signature), e.g. `jaxonomy.uq.sharding.sharded_simulate_batch`.
    Raises `ValueError` naming the bad argument; a non-finite QoI is reported by sample index.
    """
    who = "sobol_indices"
    dists = check_dists(distributions, who)
    n = check_n(n_samples, who, "n_samples", minimum=2)
    if n_bootstrap is not None:
        n_bootstrap = check_n(n_bootstrap, who, "n_bootstrap", minimum=2)
    if not 0.0 < float(ci_level) < 1.0:
        raise ValueError(f"{who}: ci_level must be in (0, 1), got {ci_level!r}")
    k_sample, k_boot = jax.random.split(as_key(key, f"{who}: key"))
    a, b, ab = saltelli_sample(dists, n, k_sample, sampling=sampling)
    groups = [a, b, *ab]
    if fused:
        y = evaluate_qoi(diagram, t_span, qoi_fn, concat_samples(groups), options, recorded_signals, who,
                         batch_runner)
        y = y.reshape(len(groups), n)
    else:
        y = np.stack([evaluate_qoi(diagram, t_span, qoi_fn, g, options, recorded_signals, who, batch_runner)
                      for g in groups])
    y_a, y_b, y_ab = y[0], y[1], y[2:]
    first, total = jansen_indices(y_a, y_b, y_ab)
    out = {name: {"first_order": float(first[i]), "total_order": float(total[i])} for i, name in enumerate(dists)}
    if n_bootstrap:
        rows = np.asarray(jax.random.randint(k_boot, (n_bootstrap, n), 0, n))
        bf, bt = jansen_indices(y_a[rows], y_b[rows], y_ab[:, rows].transpose(1, 0, 2))
        lo_q, hi_q = 50 * (1 - ci_level), 50 * (1 + ci_level)
        for i, name in enumerate(dists):
            out[name]["first_order_ci"] = tuple(float(v) for v in np.percentile(bf[:, i], [lo_q, hi_q]))
            out[name]["total_order_ci"] = tuple(float(v) for v in np.percentile(bt[:, i], [lo_q, hi_q]))
    return out
