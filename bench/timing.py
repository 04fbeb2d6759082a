"""Timing helpers shared by the bench scripts (run as `python bench/<script>.py`,
so this directory is on sys.path)."""

from __future__ import annotations

import statistics
import time


def median_times(fns, repeats: int) -> list[float]:
    """Post-warm-up medians of several functions timed in alternation (one call of
    each per round), so a slow phase of a noisy machine hits all of them alike."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return [statistics.median(ts) for ts in times]


def median_time(fn, repeats: int) -> float:
    """Post-warm-up median of one function."""
    return median_times([fn], repeats)[0]


def median_times_blocked(fast, slow, rounds: int, block: int) -> tuple[float, float]:
    """Medians of a fast function called `block` times back to back and a slow one
    called once, in `rounds` alternating rounds: both meet the same phases of a
    noisy machine, and the fast one still runs warm (the first call of each block,
    after the slow one, is left out)."""
    fast()
    slow()
    fast_times, slow_times = [], []
    for _ in range(rounds):
        for k in range(block + 1):
            t = time.perf_counter()
            fast()
            if k:
                fast_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        slow()
        slow_times.append(time.perf_counter() - t)
    return statistics.median(fast_times), statistics.median(slow_times)
