"""Shared helpers: checking a distributions dict and mapping unit-cube columns to a sample dict."""

from __future__ import annotations

from typing import Any

import numpy as np

from .distributions import Distribution


def check_dists(dists: Any, who: str, need_unit_map: bool = False) -> dict:
    """`dists` as a dict {name: Distribution}; ValueError naming the bad entry otherwise."""
    if not isinstance(dists, dict) or not dists:
        raise ValueError(f"{who}: distributions must be a non-empty dict {{param_path: Distribution}}, "
                         f"got {type(dists).__name__}")
    for name, d in dists.items():
        if not isinstance(name, str):
            raise ValueError(f"{who}: distribution names must be strings (parameter paths), got {name!r}")
        if not isinstance(d, Distribution):
            raise ValueError(f"{who}: distributions['{name}'] must be a jaxonomy.uq distribution, "
                             f"got {type(d).__name__}")
        if need_unit_map and not d.has_ppf and not d.joint:
            raise ValueError(f"{who}: distributions['{name}'] ({type(d).__name__}) is discrete and has no ppf; "
                             "sample it with sample_parameters (IID) instead")
    return dict(dists)


def check_n(n: Any, who: str, name: str = "n", minimum: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < minimum:
        raise ValueError(f"{who}: {name} must be an integer >= {minimum}, got {n!r}")
    return int(n)


def total_dim(dists: dict) -> int:
    return sum(d.n_dim for d in dists.values())


def unit_to_samples(dists: dict, u: np.ndarray) -> dict:
    """Columns of the unit-cube points `u` (n, total_dim) taken in order, one (or n_dim) per distribution."""
    out, col = {}, 0
    for name, d in dists.items():
        k = d.n_dim
        block = u[:, col:col + k] if d.joint else u[:, col]
        out[name] = np.asarray(d.from_unit(block), dtype=float)
        col += k
    return out
