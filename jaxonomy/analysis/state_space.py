"""One entry point for "something linear": `as_state_space(sys)`.

The analysis functions accept a `LinearizedSystem`, an LTI block
(`LTISystem`, `TransferFunction`, `PID`, `LTISystemDiscrete`, ...), a tuple
`(A, B, C, D)` or `(A, B, C, D, dt)`, a `scipy.signal` LTI object or a
python-control system, and read it through this function.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..framework.errors import ParameterError

__all__ = ["StateSpaceData", "as_state_space", "state_space_matrices"]


def state_space_matrices(block: str, A: Any, B: Any, C: Any, D: Any) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) as float 2-D numpy arrays of consistent shapes.

    Scalars (and a one-element 1-D `A`) become 1x1, a 1-D `B` a column and a 1-D `C` a row; `D` may be a
    scalar when p == m == 1, or zero of any shape when it is all zeros.
    Raises `ParameterError` naming `block` and the offending matrix.
    """
    def as_float(name, value):
        try:
            return np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{block}: {name}={value!r} is not a numeric matrix") from None

    A, B, C, D = as_float("A", A), as_float("B", B), as_float("C", C), as_float("D", D)
    if A.ndim == 0 or (A.ndim == 1 and A.size == 1):  # a or [a]: 1x1
        A = A.reshape(1, 1)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ParameterError(f"{block}: A must be square (n, n), got shape {A.shape}")
    n = A.shape[0]
    if B.ndim == 0:
        B = B.reshape(1, 1)
    elif B.ndim == 1:
        B = B.reshape(n, 1) if B.size == n else B.reshape(1, -1)
    if C.ndim == 0:
        C = C.reshape(1, 1)
    elif C.ndim == 1:
        C = C.reshape(1, -1)
    if B.ndim != 2 or B.shape[0] != n:
        raise ParameterError(f"{block}: B has shape {B.shape}, but A is {n}x{n}; B must be ({n}, m)")
    if C.ndim != 2 or C.shape[1] != n:
        raise ParameterError(f"{block}: C has shape {C.shape}, but A is {n}x{n}; C must be (p, {n})")
    p, m = C.shape[0], B.shape[1]
    if D.size == 1 and p * m == 1:
        D = D.reshape(1, 1)
    elif D.size == 0 or (not np.any(D) and D.shape != (p, m)):
        D = np.zeros((p, m))
    if D.ndim == 1 and D.size == p * m:
        D = D.reshape(p, m)
    if D.shape != (p, m):
        raise ParameterError(f"{block}: D has shape {D.shape}; with B ({n}, {m}) and C ({p}, {n}) it must be ({p}, {m})")
    return A, B, C, D


class StateSpaceData(NamedTuple):
    """Plain float matrices; `dt` is None for continuous time."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None

    @property
    def sizes(self) -> tuple[int, int, int]:
        """(n states, m inputs, p outputs)."""
        return self.A.shape[0], self.B.shape[1], self.C.shape[0]


def _matrices(A, B, C, D, dt) -> StateSpaceData:
    A, B, C, D = state_space_matrices("state-space system", A, B, C, D)
    if dt is not None and (dt is True or float(dt) == 0.0):
        dt = None if dt is not True else 1.0
    return StateSpaceData(A, B, C, D, None if dt is None else float(dt))


def as_state_space(sys: Any) -> StateSpaceData:
    """`sys` as `StateSpaceData(A, B, C, D, dt)`; raises `ParameterError` for anything else."""
    if isinstance(sys, StateSpaceData):
        return sys
    if isinstance(sys, tuple) and len(sys) in (4, 5):
        dt = sys[4] if len(sys) == 5 else None
        return _matrices(*(np.asarray(M, dtype=float) for M in sys[:4]), dt)
    if hasattr(sys, "_matrices") and hasattr(sys, "default_parameters"):  # an LTI block
        mats = [np.asarray(M, dtype=float) for M in sys._matrices(sys.default_parameters())]
        return _matrices(*mats, getattr(sys, "dt", None))
    if all(hasattr(sys, a) for a in ("A", "B", "C", "D")):  # LinearizedSystem, scipy/control state space
        dt = getattr(sys, "dt", None)
        return _matrices(np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float),
                         np.asarray(sys.D, float), dt)
    if hasattr(sys, "to_ss"):  # scipy.signal TransferFunction / ZerosPolesGain
        return as_state_space(sys.to_ss())
    if type(sys).__module__.startswith("control"):
        import control

        return as_state_space(control.ss(sys))
    raise ParameterError(
        f"cannot read {type(sys).__name__} as a linear system; pass a LinearizedSystem, an LTI block, "
        "a tuple (A, B, C, D[, dt]), a scipy.signal LTI or a python-control system"
    )
