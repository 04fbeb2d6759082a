"""Small numeric summaries of recorded signals, and rounding for answers.

`summarize(t, y)` gives final, min, max, the time-average `mean`, `rms` and `std` (time-weighted: every
statistic is over the exact recorded samples, not a downsampled view), `peak_time` (the time of the
largest excursion in the direction of the change, or of the largest |y| when it did not change), the
`jumps` (instant changes: an event or a discrete update records two samples at one time) with the first
`MAX_TIMES` `jump_times`, `crossing_time` (when the signal first reaches a level given in the call), plus
`rise_time` (10% to 90% of the change), `overshoot_percent` and `settling_time` when the signal moved
and has settled, so they mean something. `settling_time` counts from `start_time`, the time the signal
starts to move (a step at t = 0.5 s gives a response that starts there), not from t = 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["rnd", "rnd_list", "summarize", "summarize_signal", "downsample", "statistics", "crossing_time",
           "jump_times", "MAX_TIMES"]

MAX_TIMES = 10  # times listed per signal (jumps); the count is always given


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


def statistics(t: np.ndarray, y: np.ndarray) -> dict[str, float | None]:
    """min, max, time-weighted mean, rms and std of one scalar signal over all its samples."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if not np.all(np.isfinite(y)):
        return {"min": None, "max": None, "mean": None, "rms": None, "std": None}
    mean = _time_average(t, y)
    rms = math.sqrt(max(_time_average(t, y * y), 0.0))
    std = math.sqrt(max(_time_average(t, (y - mean) ** 2), 0.0))  # not sqrt(rms^2 - mean^2): no cancellation
    return {"min": rnd(y.min()), "max": rnd(y.max()), "mean": rnd(mean), "rms": rnd(rms), "std": rnd(std)}


def crossing_time(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """The first time `y` reaches `level` (from either side), interpolated; None if it never does."""
    d = np.asarray(y, dtype=float) - level
    if d[0] == 0:
        return float(t[0])
    hit = np.nonzero(np.sign(d[1:]) != np.sign(d[0]))[0]
    if not len(hit):
        return None
    i = int(hit[0]) + 1
    if d[i] == d[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (0 - d[i - 1]) * (t[i] - t[i - 1]) / (d[i] - d[i - 1]))


def jump_times(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Times at which the signal changes instantly (two samples at one time with different values)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    same = (np.diff(t) == 0) & (np.diff(y) != 0)
    return np.unique(t[1:][same])


def summarize(t: np.ndarray, y: np.ndarray, band: float = 0.02, level: float | None = None
              ) -> dict[str, float | None]:
    """Summary of one scalar signal sampled at times `t` (events appear as repeated times); `level`: report
    `crossing_time`, when the signal first reaches it."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.dtype.kind == "b":
        y = y.astype(float)
    finite = np.isfinite(y)
    if not finite.all():
        return {"final": rnd(y[-1]), "min": None, "max": None, "mean": None, "nonfinite": True}
    out: dict[str, Any] = {"final": rnd(y[-1]), **statistics(t, y)}
    jumps = jump_times(t, y)
    if len(jumps):
        out["jumps"] = int(len(jumps))
        out["jump_times"] = [rnd(x) for x in jumps[:MAX_TIMES]]
    if level is not None:
        out["crossing_time"] = None if (c := crossing_time(t, y, level)) is None else rnd(c)
    y0, yf = y[0], y[-1]
    change = yf - y0
    scale = max(abs(y0), abs(yf), float(np.max(np.abs(y))), 1e-12)
    if abs(change) < 1e-6 * scale or t[-1] <= t[0]:
        out["peak_time"] = rnd(t[int(np.argmax(np.abs(y)))])
        return out
    direction = np.sign(change)
    out["peak_time"] = rnd(t[int(np.argmax(direction * y))])
    tol = band * abs(change)
    outside = np.abs(y - yf) > tol
    moving = np.nonzero(np.abs(y - y0) > 1e-9 * scale)[0]
    start = t[max(int(moving[0]) - 1, 0)] if len(moving) else t[0]
    if outside.any():
        last = int(np.nonzero(outside)[0][-1])
        settle = t[min(last + 1, len(t) - 1)]
    else:
        settle = t[0]
    # Settled only if the signal stayed in the band for the last 10% of the run (or longer).
    if settle > t[0] + 0.9 * (t[-1] - t[0]):
        return out
    if start > t[0]:
        out["start_time"] = rnd(start)
    out["settling_time"] = rnd(settle - start)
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


def summarize_signal(name: str, t: np.ndarray, values: np.ndarray, max_components: int = 6,
                     levels: dict[str, float] | None = None) -> dict[str, dict]:
    """Summaries keyed by signal name; a vector signal gives one entry per component (`name[i]`); a signal of
    one value is `name` (the same signal as `name[0]` everywhere). `levels`: {name: level} for crossing_time."""
    levels = levels or {}
    values = np.asarray(values)
    if values.ndim == 1:
        return {name: summarize(t, values, level=levels.get(name, levels.get(f"{name}[0]")))}
    flat = values.reshape(len(t), -1)
    if flat.shape[1] == 1:
        return {name: summarize(t, flat[:, 0], level=levels.get(name, levels.get(f"{name}[0]")))}
    if flat.shape[1] > max_components:
        norm = np.linalg.norm(flat.astype(float), axis=1)
        return {f"{name} (norm of {flat.shape[1]})": summarize(t, norm)}
    shape = values.shape[1:]
    out = {}
    for j in range(flat.shape[1]):
        index = ",".join(str(i) for i in np.unravel_index(j, shape))
        out[f"{name}[{index}]"] = summarize(t, flat[:, j], level=levels.get(f"{name}[{index}]"))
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
