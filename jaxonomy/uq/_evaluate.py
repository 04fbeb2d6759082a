"""Running a quantity of interest over a sample dict: a plain function, or `simulate_batch` of a diagram."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np


def sample_size(samples: dict, who: str) -> int:
    sizes = {k: int(np.shape(v)[0]) for k, v in samples.items()}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"{who}: the sample arrays have different lengths {sizes}")
    return next(iter(sizes.values()))


def evaluate_qoi(diagram: Any, t_span: Any, qoi_fn: Callable, samples: dict, options: Any,
                 recorded_signals: Any, who: str, batch_runner: Callable | None = None) -> np.ndarray:
    """`qoi_fn(samples)` when `diagram` is None, else `qoi_fn(simulate_batch(diagram, ...))`; checked to be
    a finite (N,) array (a non-finite value is reported by sample index, never dropped)."""
    if not callable(qoi_fn):
        raise ValueError(f"{who}: qoi_fn must be callable, got {type(qoi_fn).__name__}")
    n = sample_size(samples, who)
    if diagram is None:
        y = qoi_fn(samples)
    else:
        from ..simulation.batch import simulate_batch

        if t_span is None:
            raise ValueError(f"{who}: t_span is needed to simulate the diagram, e.g. t_span=(0.0, 10.0)")
        results = (batch_runner or simulate_batch)(diagram, t_span, param_batches=samples, options=options,
                                 recorded_signals=recorded_signals)
        y = qoi_fn(results)
    y = np.asarray(y, dtype=float)
    if y.shape != (n,):
        raise ValueError(f"{who}: qoi_fn must return one value per sample, shape ({n},); got shape {y.shape}")
    bad = np.nonzero(~np.isfinite(y))[0]
    if bad.size:
        raise ValueError(f"{who}: qoi_fn gave non-finite values for {bad.size} of {n} samples (indices "
                         f"{bad[:10].tolist()}{'...' if bad.size > 10 else ''}); fix the model or the ranges")
    return y


def concat_samples(parts: list[dict]) -> dict:
    return {k: np.concatenate([np.asarray(p[k]) for p in parts], axis=0) for k in parts[0]}
