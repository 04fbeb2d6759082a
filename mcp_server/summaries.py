"""Small numeric summaries of recorded signals, and rounding for answers.

`summarize(t, y)` gives final, min, max and the time-average, plus
`rise_time` (10% to 90% of the change), `overshoot_percent` and
`settling_time` (last entry into a 2% band around the final value) when the
signal moved and has settled, so they mean something.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["rnd", "rnd_list", "summarize", "summarize_signal", "downsample"]


def rnd(x: Any, digits: int = 6) -> float | None:
    """`x` rounded to `digits` significant digits (None for NaN)."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x) or x == 0.0:
        return x
    return float(f"{x:.{digits}g}")


def rnd_list(a: Any, digits: int = 6) -> Any:
    arr = np.asarray(a)
    if arr.ndim == 0:
        return rnd(arr, digits)
    return [rnd_list(v, digits) for v in arr]


def _time_average(t: np.ndarray, y: np.ndarray) -> float:
    span = t[-1] - t[0]
    if span <= 0:
        return float(np.mean(y))
    return float(np.trapezoid(y, t) / span)


def summarize(t: np.ndarray, y: np.ndarray, band: float = 0.02) -> dict[str, float | None]:
    """Summary of one scalar signal sampled at times `t` (events appear as repeated times)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.dtype.kind == "b":
        y = y.astype(float)
    finite = np.isfinite(y)
    if not finite.all():
        return {"final": rnd(y[-1]), "min": None, "max": None, "mean": None, "nonfinite": True}
    out: dict[str, float | None] = {
        "final": rnd(y[-1]), "min": rnd(y.min()), "max": rnd(y.max()), "mean": rnd(_time_average(t, y)),
    }
    y0, yf = y[0], y[-1]
    change = yf - y0
    scale = max(abs(y0), abs(yf), float(np.max(np.abs(y))), 1e-12)
    if abs(change) < 1e-6 * scale or t[-1] <= t[0]:
        return out
    tol = band * abs(change)
    outside = np.abs(y - yf) > tol
    if outside.any():
        last = int(np.nonzero(outside)[0][-1])
        settle = t[min(last + 1, len(t) - 1)]
    else:
        settle = t[0]
    # Settled only if the signal stayed in the band for the last 10% of the run (or longer).
    if settle > t[0] + 0.9 * (t[-1] - t[0]):
        return out
    out["settling_time"] = rnd(settle - t[0])
    direction = np.sign(change)
    peak = np.max(direction * (y - yf))
    out["overshoot_percent"] = rnd(max(peak, 0.0) / abs(change) * 100.0, 4)
    progress = direction * (y - y0) / abs(change)
    i10 = np.nonzero(progress >= 0.1)[0]
    i90 = np.nonzero(progress >= 0.9)[0]
    if len(i10) and len(i90):
        out["rise_time"] = rnd(_crossing(t, progress, i90[0], 0.9) - _crossing(t, progress, i10[0], 0.1))
    return out


def _crossing(t: np.ndarray, p: np.ndarray, i: int, level: float) -> float:
    """Time where `p` first reaches `level`, interpolated between samples i-1 and i."""
    if i == 0 or p[i] == p[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (level - p[i - 1]) * (t[i] - t[i - 1]) / (p[i] - p[i - 1]))


def summarize_signal(name: str, t: np.ndarray, values: np.ndarray, max_components: int = 6) -> dict[str, dict]:
    """Summaries keyed by signal name; a vector signal gives one entry per component (`name[i]`)."""
    values = np.asarray(values)
    if values.ndim == 1:
        return {name: summarize(t, values)}
    flat = values.reshape(len(t), -1)
    if flat.shape[1] == 1:
        return {name: summarize(t, flat[:, 0])}
    if flat.shape[1] > max_components:
        norm = np.linalg.norm(flat.astype(float), axis=1)
        return {f"{name} (norm of {flat.shape[1]})": summarize(t, norm)}
    shape = values.shape[1:]
    out = {}
    for j in range(flat.shape[1]):
        index = ",".join(str(i) for i in np.unravel_index(j, shape))
        out[f"{name}[{index}]"] = summarize(t, flat[:, j])
    return out


def downsample(t: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """At most `max_points` samples, keeping the first, the last and each bucket's extremes."""
    n = len(t)
    if n <= max_points:
        return t, y
    flat = np.asarray(y).reshape(n, -1).astype(float)
    buckets = max(1, (max_points - 2) // 2)
    edges = np.linspace(1, n - 1, buckets + 1).astype(int)
    keep = {0, n - 1}
    score = np.abs(flat).sum(axis=1) if flat.shape[1] > 1 else flat[:, 0]
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        seg = score[a:b]
        keep.add(a + int(np.argmin(seg)))
        keep.add(a + int(np.argmax(seg)))
    index = np.array(sorted(keep))[:max_points]
    return t[index], np.asarray(y)[index]
