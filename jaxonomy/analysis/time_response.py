"""Step and impulse responses of linear systems, exact on a uniform time grid.

A continuous system is propagated with its zero-order-hold discretisation on
the grid, which is exact for a step input (held constant); the impulse
response is the free response from x(0) = B. Results are indexed
`[time, output, input]`: column j is the response to a unit step (impulse) on
input j alone, from a zero state.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import scipy.linalg

from ..framework.errors import ParameterError
from .state_space import as_state_space

__all__ = ["TimeResponse", "step_response", "impulse_response", "default_time_grid"]


@dataclasses.dataclass(frozen=True)
class TimeResponse:
    """`time` (N,), `outputs` (N, p, m), `states` (N, n, m)."""

    time: np.ndarray
    outputs: np.ndarray
    states: np.ndarray

    def siso(self) -> np.ndarray:
        """The (N,) output of a single-input single-output system."""
        if self.outputs.shape[1:] != (1, 1):
            raise ParameterError(f"the system has {self.outputs.shape[1]} outputs and {self.outputs.shape[2]} "
                                 "inputs; index outputs[:, i, j] for one channel")
        return self.outputs[:, 0, 0]


def default_time_grid(sys: Any, n_max: int = 10000) -> np.ndarray:
    """0 to about 7 slowest time constants (2 periods of the slowest oscillation), resolving the fastest mode."""
    ss = as_state_space(sys)
    poles = np.linalg.eigvals(ss.A) if ss.A.size else np.zeros(0)
    if ss.dt is not None:
        with np.errstate(divide="ignore"):
            poles = np.log(poles.astype(complex)) / ss.dt
        poles = poles[np.isfinite(poles)]
    rates = []
    for p in poles:
        if abs(p.real) > 1e-9:
            rates.append(abs(p.real) / 7.0)
        if abs(p.imag) > 1e-9:
            rates.append(abs(p.imag) / (4 * np.pi))
    slow = min(rates) if rates else 1.0
    t_final = 1.0 / slow
    if ss.dt is not None:
        n = int(min(max(np.ceil(t_final / ss.dt), 10), n_max))
        return np.arange(n + 1) * ss.dt
    fast = max((abs(p) for p in poles), default=1.0)
    dt = min(t_final / 500.0, 0.2 / max(fast, 1e-12))
    n = int(min(np.ceil(t_final / dt), n_max))
    return np.linspace(0.0, t_final, n + 1)


def _uniform_step(t: np.ndarray, what: str) -> float:
    if t.ndim != 1 or t.size < 2:
        raise ParameterError(f"{what}: t must be a 1-D grid of at least two times")
    steps = np.diff(t)
    h = float(t[1] - t[0])
    if not h > 0 or np.max(np.abs(steps - h)) > 1e-9 * max(1.0, abs(t[-1])):
        raise ParameterError(f"{what}: t must be uniformly spaced and increasing (as np.linspace gives)")
    return h


def _propagate(Phi, Gamma, C, D, x0, u, N) -> tuple[np.ndarray, np.ndarray]:
    n, m = Gamma.shape
    xs = np.zeros((N, n, m))
    x = x0.copy()
    for k in range(N):
        xs[k] = x
        x = Phi @ x + Gamma @ u
    ys = C @ xs + D @ u
    return xs, ys


def step_response(sys: Any, t: Any = None) -> TimeResponse:
    """Unit-step response on each input from a zero state, at the times `t`.

    `t` is a uniform grid starting at 0 (default `default_time_grid(sys)`); for a
    discrete system it is k*dt. Matches python-control's `step_response` and
    `scipy.signal.step`/`dstep`.
    """
    ss = as_state_space(sys)
    n, m, p = ss.sizes
    t = default_time_grid(ss) if t is None else np.asarray(t, dtype=float)
    if ss.dt is not None:
        Phi, Gamma = ss.A, ss.B
        if t.size and (np.max(np.abs(t / ss.dt - np.round(t / ss.dt))) > 1e-9 or t[0] != 0):
            raise ParameterError(f"step_response: t must be 0, dt, 2 dt, ... for a discrete system (dt={ss.dt})")
        N = int(np.round(t[-1] / ss.dt)) + 1
        xs, ys = _propagate(Phi, Gamma, ss.C, ss.D, np.zeros((n, m)), np.eye(m), N)
        k = np.round(t / ss.dt).astype(int)
        return TimeResponse(time=t, outputs=ys[k], states=xs[k])
    h = _uniform_step(t, "step_response")
    E = scipy.linalg.expm(np.block([[ss.A, ss.B], [np.zeros((m, n + m))]]) * h)
    xs, ys = _propagate(E[:n, :n], E[:n, n:], ss.C, ss.D, np.zeros((n, m)), np.eye(m), t.size)
    if abs(t[0]) > 0:
        # Shift: the grid is uniform but starts later; the step is applied at time 0.
        E0 = scipy.linalg.expm(np.block([[ss.A, ss.B], [np.zeros((m, n + m))]]) * t[0])
        x0 = E0[:n, n:]
        xs, ys = _propagate(E[:n, :n], E[:n, n:], ss.C, ss.D, x0, np.eye(m), t.size)
    return TimeResponse(time=t, outputs=ys, states=xs)


def impulse_response(sys: Any, t: Any = None) -> TimeResponse:
    """Unit-impulse response on each input from a zero state.

    Continuous: y(t) = C e^{At} B, the free response from x(0+) = B (the
    impulse D delta(t) of a system with feedthrough is not representable and is
    left out, as python-control does). Discrete: the response to the unit pulse
    u[0] = 1 (as `scipy.signal.dimpulse`).
    """
    ss = as_state_space(sys)
    n, m, p = ss.sizes
    t = default_time_grid(ss) if t is None else np.asarray(t, dtype=float)
    if ss.dt is not None:
        N = int(np.round(t[-1] / ss.dt)) + 1
        xs = np.zeros((N, n, m))
        x = np.zeros((n, m))
        ys = np.zeros((N, p, m))
        for k in range(N):
            u = np.eye(m) if k == 0 else np.zeros((m, m))
            xs[k] = x
            ys[k] = ss.C @ x + ss.D @ u
            x = ss.A @ x + ss.B @ u
        k = np.round(t / ss.dt).astype(int)
        return TimeResponse(time=t, outputs=ys[k], states=xs[k])
    h = _uniform_step(t, "impulse_response")
    Phi = scipy.linalg.expm(ss.A * h)
    x0 = scipy.linalg.expm(ss.A * t[0]) @ ss.B if t[0] else ss.B.copy()
    xs = np.zeros((t.size, n, m))
    x = x0
    for k in range(t.size):
        xs[k] = x
        x = Phi @ x
    return TimeResponse(time=t, outputs=ss.C @ xs, states=xs)
