"""Quasi-Monte Carlo: Sobol and Halton points, and sample dicts through each distribution's ppf.

`sobol_sequence` is SciPy's `scipy.stats.qmc.Sobol` (Joe-Kuo directions, Owen
scrambling). `halton_sequence` is the radical-inverse sequence in the given
prime bases starting at index 1 (index 0 is the origin), optionally scrambled
by a random permutation of the digits at each position of each base.
"""

from __future__ import annotations

import warnings
from typing import Any, Sequence

import numpy as np
import scipy.stats.qmc as qmc

from ._unit import check_dists, check_n, total_dim, unit_to_samples

__all__ = ["quasi_monte_carlo", "sobol_sequence", "halton_sequence", "first_primes"]


def first_primes(d: int) -> list[int]:
    primes, c = [], 2
    while len(primes) < d:
        if all(c % p for p in primes if p * p <= c):
            primes.append(c)
        c += 1
    return primes


def _seed(seed: Any, who: str):
    if seed is None or isinstance(seed, (int, np.integer, np.random.Generator)) and not isinstance(seed, bool):
        return seed
    raise ValueError(f"{who}: seed must be an int, a numpy Generator or None, got {type(seed).__name__}")


def sobol_sequence(n: int, d: int, seed: Any = None, scramble: bool = True) -> np.ndarray:
    """`n` Sobol points in [0, 1)^d (SciPy's generator). Balance needs `n` a power of 2."""
    n, d = check_n(n, "sobol_sequence"), check_n(d, "sobol_sequence", "d")
    engine = qmc.Sobol(d, scramble=bool(scramble), seed=_seed(seed, "sobol_sequence"))
    with warnings.catch_warnings():
        # n not a power of 2 loses balance; said in the docstring, not on every call.
        warnings.simplefilter("ignore", UserWarning)
        return engine.random(n)


def halton_sequence(n: int, d: int, base_primes: Sequence[int] | None = None, scramble: bool = False,
                    seed: Any = None) -> np.ndarray:
    """`n` Halton points in [0, 1)^d, indices 1..n, in bases `base_primes` (default the first d primes).

    The bases must be d distinct integers >= 2 (coprime for a low-discrepancy
    sequence). `scramble=True` permutes the digits 0..b-1 at every digit
    position of every base, randomly from `seed` (0 stays 0, so that trailing
    zeros stay zeros and the points stay in [0, 1))."""
    n, d = check_n(n, "halton_sequence"), check_n(d, "halton_sequence", "d")
    bases = first_primes(d) if base_primes is None else [int(b) for b in base_primes]
    if len(bases) != d:
        raise ValueError(f"halton_sequence: base_primes needs d={d} bases, got {len(bases)}")
    if any(b < 2 for b in bases) or len(set(bases)) != d:
        raise ValueError(f"halton_sequence: base_primes must be distinct integers >= 2, got {bases}")
    rng = np.random.default_rng(_seed(seed, "halton_sequence"))
    idx = np.arange(1, n + 1, dtype=np.int64)
    out = np.empty((n, d))
    for j, b in enumerate(bases):
        digits = int(np.ceil(np.log(n + 1) / np.log(b))) + 1
        x, i, scale = np.zeros(n), idx.copy(), 1.0 / b
        for _ in range(digits):
            digit = i % b
            if scramble:
                perm = np.concatenate([[0], 1 + rng.permutation(b - 1)])
                digit = perm[digit]
            x += digit * scale
            i //= b
            scale /= b
        out[:, j] = x
    return out


def quasi_monte_carlo(dists: dict, n: int, seed: Any = None, scramble: bool = True,
                      sequence: str = "sobol") -> dict:
    """A sample dict from `n` Sobol or Halton points mapped through each distribution's ppf."""
    dists = check_dists(dists, "quasi_monte_carlo", need_unit_map=True)
    n = check_n(n, "quasi_monte_carlo")
    d = total_dim(dists)
    if sequence == "sobol":
        u = sobol_sequence(n, d, seed=seed, scramble=scramble)
    elif sequence == "halton":
        u = halton_sequence(n, d, scramble=scramble, seed=seed)
    else:
        raise ValueError(f"quasi_monte_carlo: sequence must be 'sobol' or 'halton', got {sequence!r}")
    if not scramble:
        # Unscrambled Sobol starts at the origin, where unbounded ppfs are infinite; shift half a cell.
        u = np.clip(u, 0.5 / n, 1 - 0.5 / n) if sequence == "sobol" else u
    return unit_to_samples(dists, u)
