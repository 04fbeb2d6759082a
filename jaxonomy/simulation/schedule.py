"""Periodic events on an exact integer time base.

Each distinct (period, offset) pair is a rate group. Periods and offsets are
turned into fractions and put over a common denominator D, so the k-th event
of a group is at the integer tick `offset*D + k*period*D` and events of
different groups coincide exactly when they should (0.1 s and 0.3 s groups
meet every 0.3 s; a 1/3 s period never drifts). Times are `t0 + tick / D`.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Sequence

import numpy as np

__all__ = ["Schedule", "NEVER"]

NEVER = np.iinfo(np.int64).max
_MAX_DEN = 10**9


def _fraction(x: float) -> Fraction:
    f = Fraction(x).limit_denominator(_MAX_DEN)
    if abs(float(f) - x) > 1e-12 * max(1.0, abs(x)):
        f = Fraction(round(x * _MAX_DEN), _MAX_DEN)
    return f


class Schedule:
    """Rate groups of a plan's periodic events, with integer ticks."""

    def __init__(self, entries: Sequence[tuple[float, float, bool]]):
        keys: list[tuple[float, float, bool]] = []
        self.entry_group: list[int] = []
        for period, offset, absolute in entries:
            key = (float(period), float(offset), bool(absolute))
            if key not in keys:
                keys.append(key)
            self.entry_group.append(keys.index(key))
        self.groups = keys
        fracs = [(None if math.isinf(p) else _fraction(p), _fraction(o)) for p, o, _ in keys]
        self.absolute = np.array([a for _, _, a in keys], dtype=bool)
        den = 1
        for p, o in fracs:
            for f in (p, o):
                if f is not None:
                    den = den * f.denominator // math.gcd(den, f.denominator)
        if den > 10**12:  # too many incommensurate rates: fall back to nanosecond ticks
            den = 10**9
        self.denominator = den
        self.period_ticks = np.array([NEVER if p is None else round(p * den) for p, _ in fracs], dtype=np.int64)
        self.offset_ticks = np.array([round(o * den) for _, o in fracs], dtype=np.int64)

    @property
    def num_groups(self) -> int:
        return len(self.groups)

    @property
    def min_period(self) -> float:
        finite = [p for p, _, _ in self.groups if not math.isinf(p)]
        return min(finite) if finite else math.inf
