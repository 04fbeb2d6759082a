"""Frequency-domain analysis: responses, Bode and Nyquist data, margins, poles and zeros.

All functions take anything `as_state_space` reads (a `LinearizedSystem`, an
LTI block, `(A, B, C, D[, dt])`, scipy or python-control systems) and return
dataclasses of numpy arrays. Frequencies are in rad/s; a discrete system with
sample period dt is evaluated at z = exp(j w dt), for 0 < w <= pi/dt.
Responses are indexed `[frequency, output, input]`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from ..framework.errors import ParameterError
from .state_space import StateSpaceData, as_state_space

__all__ = [
    "FrequencyResponse",
    "BodeData",
    "NyquistData",
    "StabilityMargins",
    "PoleZeroMap",
    "frequency_response",
    "bode_data",
    "nyquist_data",
    "margins",
    "pole_zero_map",
    "default_frequencies",
    "evaluate_transfer",
]


@dataclasses.dataclass(frozen=True)
class FrequencyResponse:
    """G(jw) at `omega` (rad/s): `response[k, i, j]` from input j to output i."""

    omega: np.ndarray
    response: np.ndarray

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def magnitude_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase(self) -> np.ndarray:
        """Phase in radians, unwrapped along frequency."""
        return np.unwrap(np.angle(self.response), axis=0)

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(self.phase)

    def siso(self) -> np.ndarray:
        """The (N,) response of a single-input single-output system."""
        if self.response.shape[1:] != (1, 1):
            raise ParameterError(f"the system has {self.response.shape[1]} outputs and {self.response.shape[2]} "
                                 "inputs; index response[:, i, j] for one channel")
        return self.response[:, 0, 0]


@dataclasses.dataclass(frozen=True)
class BodeData:
    """Bode diagram: `magnitude` (absolute), `magnitude_db`, `phase_deg` (unwrapped), indexed [k, i, j]."""

    omega: np.ndarray
    magnitude: np.ndarray
    magnitude_db: np.ndarray
    phase_deg: np.ndarray


@dataclasses.dataclass(frozen=True)
class NyquistData:
    """Nyquist curve for w in `omega` (positive frequencies; the negative ones mirror it): real and imaginary parts."""

    omega: np.ndarray
    real: np.ndarray
    imag: np.ndarray


@dataclasses.dataclass(frozen=True)
class StabilityMargins:
    """Classical margins of a SISO loop transfer L (the loop is closed with negative feedback).

    - `gain_margin`: factor by which the gain can grow before instability, 1/|L| where
      the phase is -180 deg (`phase_crossover_frequency`); inf if the phase never crosses.
    - `phase_margin`: 180 + angle(L) in degrees where |L| = 1 (`gain_crossover_frequency`);
      inf if the gain never crosses 1.
    - `gain_margin_db`: 20 log10(gain_margin).
    Where several crossings exist, the one closest to instability is reported (as
    python-control's `margin`); all of them are in `phase_crossovers` and `gain_crossovers`.
    """

    gain_margin: float
    phase_margin: float
    phase_crossover_frequency: float
    gain_crossover_frequency: float
    phase_crossovers: np.ndarray
    gain_crossovers: np.ndarray

    @property
    def gain_margin_db(self) -> float:
        return float(20.0 * np.log10(self.gain_margin))


@dataclasses.dataclass(frozen=True)
class PoleZeroMap:
    """Poles (eigenvalues of A) and transmission zeros (square systems; empty otherwise)."""

    poles: np.ndarray
    zeros: np.ndarray
    dt: float | None = None


def evaluate_transfer(ss: StateSpaceData, s: np.ndarray) -> np.ndarray:
    """C (sI - A)^-1 B + D at the complex points `s` (or z for discrete), shape (N, p, m)."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n, m, p = ss.sizes
    if n == 0:
        return np.broadcast_to(ss.D.astype(complex), (s.size, p, m)).copy()
    # A Hessenberg form would be faster for long grids; a batched solve is exact and simple.
    M = s[:, None, None] * np.eye(n) - ss.A
    X = np.linalg.solve(M, np.broadcast_to(ss.B.astype(complex), (s.size, n, m)))
    return ss.C @ X + ss.D


def _points(ss: StateSpaceData, omega: np.ndarray) -> np.ndarray:
    return np.exp(1j * omega * ss.dt) if ss.dt is not None else 1j * omega


def default_frequencies(sys: Any, n: int = 1000) -> np.ndarray:
    """A log-spaced grid two decades either side of the system's poles and zeros (up to pi/dt when discrete)."""
    ss = as_state_space(sys)
    pz = pole_zero_map(ss)
    features = np.concatenate([pz.poles, pz.zeros])
    if ss.dt is not None:
        with np.errstate(divide="ignore"):
            features = np.log(features.astype(complex)) / ss.dt
    mags = np.abs(features[np.isfinite(features)])
    mags = mags[mags > 1e-12]
    lo, hi = (mags.min() / 100.0, mags.max() * 100.0) if mags.size else (1e-2, 1e2)
    if ss.dt is not None:
        hi = min(hi, np.pi / ss.dt)
        lo = min(lo, hi / 1e3)
    return np.logspace(np.log10(lo), np.log10(hi), n)


def frequency_response(sys: Any, omega: Any = None) -> FrequencyResponse:
    """G at the frequencies `omega` (rad/s; default `default_frequencies(sys)`)."""
    ss = as_state_space(sys)
    omega = default_frequencies(ss) if omega is None else np.atleast_1d(np.asarray(omega, dtype=float))
    return FrequencyResponse(omega=omega, response=evaluate_transfer(ss, _points(ss, omega)))


def bode_data(sys: Any, omega: Any = None) -> BodeData:
    """Magnitude and phase over `omega`; see `frequency_response`."""
    fr = frequency_response(sys, omega)
    return BodeData(omega=fr.omega, magnitude=fr.magnitude, magnitude_db=fr.magnitude_db, phase_deg=fr.phase_deg)


def nyquist_data(sys: Any, omega: Any = None) -> NyquistData:
    """Real and imaginary parts of G over `omega`; see `frequency_response`."""
    fr = frequency_response(sys, omega)
    return NyquistData(omega=fr.omega, real=fr.response.real, imag=fr.response.imag)


def _siso(ss: StateSpaceData, what: str) -> None:
    n, m, p = ss.sizes
    if (m, p) != (1, 1):
        raise ParameterError(f"{what} needs a single-input single-output loop; this system has {m} input(s) and "
                             f"{p} output(s). Select one channel, e.g. linearize(..., output_index=0)")


def _roots_on_grid(fun, grid: np.ndarray) -> list[float]:
    """Roots of a real function of log-frequency, bracketed on a grid then refined with Brent's method."""
    values = np.array([fun(w) for w in grid])
    roots = []
    for k in range(len(grid) - 1):
        a, b = values[k], values[k + 1]
        if not (np.isfinite(a) and np.isfinite(b)):
            continue
        if a == 0.0:
            roots.append(float(np.exp(grid[k])))
        elif a * b < 0:
            r = scipy.optimize.brentq(fun, grid[k], grid[k + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps,
                                      maxiter=200)
            roots.append(float(np.exp(r)))
    return roots


def margins(sys: Any, omega: Any = None) -> StabilityMargins:
    """Gain and phase margins of the SISO loop transfer `sys` and their crossover frequencies.

    Crossings are bracketed on a dense log grid (`omega`, default four decades
    beyond the poles and zeros, 4000 points) and refined to machine precision
    with Brent's method. Raises `ParameterError` for a MIMO system.

    ```python
    m = margins((A, B, C, D))
    m.gain_margin, m.phase_margin, m.gain_crossover_frequency
    ```
    """
    ss = as_state_space(sys)
    _siso(ss, "margins")
    if omega is None:
        base = default_frequencies(ss, 2)
        lo, hi = base[0] / 100.0, base[-1] * 100.0
        if ss.dt is not None:
            hi = np.pi / ss.dt
        omega = np.logspace(np.log10(lo), np.log10(hi), 4000)
    grid = np.log(np.asarray(omega, dtype=float))

    def L(logw):
        return evaluate_transfer(ss, _points(ss, np.atleast_1d(np.exp(logw))))[0, 0, 0]

    gain_cross = _roots_on_grid(lambda lw: np.log(np.abs(L(lw))), grid)
    phase_cross = [w for w in _roots_on_grid(lambda lw: L(lw).imag, grid)
                   if L(np.log(w)).real < 0]
    gm, wpc = np.inf, np.nan
    if phase_cross:
        gms = np.array([1.0 / np.abs(L(np.log(w))) for w in phase_cross])
        k = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = float(gms[k]), phase_cross[k]
    pm, wgc = np.inf, np.nan
    if gain_cross:
        pms = np.array([np.remainder(np.degrees(np.angle(L(np.log(w)))), 360.0) - 180.0 for w in gain_cross])
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[k]), gain_cross[k]
    return StabilityMargins(gain_margin=gm, phase_margin=pm, phase_crossover_frequency=wpc,
                            gain_crossover_frequency=wgc, phase_crossovers=np.asarray(phase_cross),
                            gain_crossovers=np.asarray(gain_cross))


def pole_zero_map(sys: Any) -> PoleZeroMap:
    """Poles and transmission zeros (finite generalised eigenvalues of the Rosenbrock pencil).

    Zeros are computed for square systems (as many inputs as outputs); for other
    shapes `zeros` is empty.
    """
    ss = as_state_space(sys)
    n, m, p = ss.sizes
    poles = np.linalg.eigvals(ss.A) if n else np.zeros(0, complex)
    zeros = np.zeros(0, complex)
    if m == p and m > 0 and n > 0:
        M = np.block([[ss.A, ss.B], [ss.C, ss.D]])
        N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((p, n)), np.zeros((p, m))]])
        alpha, beta = scipy.linalg.eigvals(M, N, homogeneous_eigvals=True)
        scale = max(1.0, np.abs(M).max())
        finite = np.abs(beta) > 1e-10 * np.maximum(np.abs(alpha) / scale, 1.0)
        zeros = alpha[finite] / beta[finite]
    return PoleZeroMap(poles=poles, zeros=np.sort_complex(zeros), dt=ss.dt)
