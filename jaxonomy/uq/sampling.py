"""Monte Carlo and Latin hypercube samplers returning sample dicts `{param_path: (N,) array}`.

Joint distributions give `(N, n_dim)` arrays. Samples are reproducible from
the key (a `jax.random.PRNGKey` or an int seed).

```python
from jaxonomy.uq import Normal, Uniform, latin_hypercube_sample
s = latin_hypercube_sample({"plant.k": Uniform(1.0, 2.0), "plant.c": Normal(0.5, 0.1)}, 64, 0)
assert s["plant.k"].shape == (64,)
```
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from ._unit import check_dists, check_n, total_dim, unit_to_samples
from .distributions import as_key, host_rng

__all__ = ["sample_parameters", "latin_hypercube_sample", "latin_hypercube_centered_sample", "lhs_unit"]


def sample_parameters(dists: dict, n: int, key: Any) -> dict:
    """`n` IID draws of each distribution (independent keys split from `key`)."""
    dists = check_dists(dists, "sample_parameters")
    n = check_n(n, "sample_parameters")
    keys = jax.random.split(as_key(key), len(dists))
    return {name: np.asarray(d.sample(k, (n,)), dtype=float) for (name, d), k in zip(dists.items(), keys)}


def lhs_unit(n: int, d: int, key: Any, centered: bool = False) -> np.ndarray:
    """Latin hypercube points in [0, 1)^d: each column has exactly one point in each of the
    n strata [i/n, (i+1)/n), at a uniform position (or the centre with `centered`).
    The permutations and positions come from a NumPy generator seeded by the key's bits."""
    rng = host_rng(key)
    perms = rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T
    offset = 0.5 if centered else rng.random((n, d))
    return (perms + offset) / n


def latin_hypercube_sample(dists: dict, n: int, key: Any) -> dict:
    """A Latin hypercube of `n` points mapped through each distribution's ppf (joint ones: their copula)."""
    dists = check_dists(dists, "latin_hypercube_sample", need_unit_map=True)
    n = check_n(n, "latin_hypercube_sample")
    return unit_to_samples(dists, lhs_unit(n, total_dim(dists), as_key(key)))


def latin_hypercube_centered_sample(dists: dict, n: int, key: Any = None) -> dict:
    """A Latin hypercube with every point at its stratum's centre. Deterministic when `key` is None
    (the permutations then come from PRNGKey(0))."""
    dists = check_dists(dists, "latin_hypercube_centered_sample", need_unit_map=True)
    n = check_n(n, "latin_hypercube_centered_sample")
    return unit_to_samples(dists, lhs_unit(n, total_dim(dists), as_key(key), centered=True))
