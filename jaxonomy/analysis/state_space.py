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

__all__ = ["StateSpaceData", "as_state_space"]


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
    from ..library.linear_system import state_space_matrices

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
