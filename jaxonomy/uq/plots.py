"""Plots of UQ results (matplotlib, Agg): percentile bands over time and index bars with intervals.

Each returns the PNG bytes (and writes them to `path` when given); figures are
small (default 5 x 3 in at 80 dpi, 15-30 kB).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

__all__ = ["plot_percentile_bands", "plot_indices"]


def _pyplot():
    try:
        import matplotlib
    except ImportError as error:  # pragma: no cover - matplotlib is in the plot/mcp extras
        raise ImportError("jaxonomy.uq plots need matplotlib: pip install 'jaxonomy[plot]'") from error
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, plt, path) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    data = buf.getvalue()
    if path is not None:
        with open(path, "wb") as fh:
            fh.write(data)
    return data


def plot_percentile_bands(result: Any, signal: str, *, component: int | None = None, path: Any = None,
                          size: tuple = (5.0, 3.0), dpi: int = 80) -> bytes:
    """The mean of `signal` over time with the outer percentile band and the median, from a
    `PropagationResult`. `component` picks one element of a vector signal (default 0)."""
    if signal not in result.mean:
        raise ValueError(f"plot_percentile_bands: signal '{signal}' is not in the result; "
                         f"recorded: {sorted(result.mean)}")
    plt = _pyplot()

    def pick(a):
        a = np.asarray(a)
        extra = a.shape[1:] if a.ndim > 1 else ()
        if not extra:
            return a
        return a.reshape(a.shape[0], -1)[:, component or 0]

    levels = result.percentile_levels
    pct = np.asarray(result.percentiles[signal])
    fig, ax = plt.subplots(figsize=size, dpi=dpi)
    lo, hi = int(np.argmin(levels)), int(np.argmax(levels))
    ax.fill_between(result.time, pick(pct[lo]), pick(pct[hi]), alpha=0.3,
                    label=f"{levels[lo]:g}-{levels[hi]:g} %")
    if 50.0 in levels:
        ax.plot(result.time, pick(pct[levels.index(50.0)]), "--", lw=1, label="median")
    ax.plot(result.time, pick(result.mean[signal]), lw=1.5, label="mean")
    ax.set_xlabel("time")
    ax.set_ylabel(signal if component is None else f"{signal}[{component}]")
    ax.set_title(f"{result.n_succeeded} of {result.n_samples} runs", fontsize=9)
    ax.legend(fontsize=7)
    return _finish(fig, plt, path)


def plot_indices(indices: dict, *, keys: tuple = ("first_order", "total_order"), path: Any = None,
                 size: tuple = (5.0, 3.0), dpi: int = 80, title: str | None = None) -> bytes:
    """Bars of `sobol_indices` (first and total order, with `*_ci` error bars when present) or of
    `morris_screening` (pass `keys=("mu_star", "sigma")`), one group per parameter."""
    if not isinstance(indices, dict) or not indices:
        raise ValueError("plot_indices: indices must be the non-empty dict of sobol_indices or morris_screening")
    names = list(indices)
    for k in keys:
        if any(k not in indices[n] for n in names):
            raise ValueError(f"plot_indices: '{k}' is missing from some entries; keys={keys!r}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=size, dpi=dpi)
    x = np.arange(len(names))
    width = 0.8 / len(keys)
    for j, k in enumerate(keys):
        vals = np.array([indices[n][k] for n in names])
        err = None
        if all(f"{k}_ci" in indices[n] for n in names):
            ci = np.array([indices[n][f"{k}_ci"] for n in names])
            err = np.abs(np.stack([vals - ci[:, 0], ci[:, 1] - vals]))
        ax.bar(x + (j - (len(keys) - 1) / 2) * width, vals, width, yerr=err, capsize=3, label=k)
    ax.set_xticks(x, names, rotation=20, fontsize=8)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    return _finish(fig, plt, path)
