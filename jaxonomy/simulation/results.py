"""`SimulationResults` and helpers to read them."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple

import numpy as np

from ..framework.errors import JaxonomyError, OptionsError

__all__ = ["SimulationResults", "SimulationStats", "ResultsOptions", "ResultsMode", "ResultsQueryError"]


class ResultsQueryError(JaxonomyError, ValueError, KeyError):
    """A `SimulationResults` look-up failed: no recordings, an unknown signal, a time
    out of range. A `ValueError` (as in Jaxonomy 3.1) and a `KeyError` (for signals)."""


class ResultsMode(enum.Enum):
    """How samples are recorded. Only `auto` (every step, tick and event) exists."""

    auto = "auto"


@dataclasses.dataclass(frozen=True)
class ResultsOptions:
    """`simulate(..., results_options=ResultsOptions(...))`.

    - `mode`: only `ResultsMode.auto`; any other value raises `NotImplementedError`.
    - `max_results_interval`: samples at most this far apart: it caps
      `SimulatorOptions.max_minor_step_size` (and `max_major_step_length`, so a
      model without continuous state is sampled too).
    - `fixed_results_interval`: the returned `time` is the grid t0, t0 + h, ...
      (up to t_end) and `outputs` are the recorded signals linearly interpolated
      onto it (host runs; under `jax.jit` it raises `OptionsError`).
    """

    mode: Any = ResultsMode.auto
    max_results_interval: float | None = None
    fixed_results_interval: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in (ResultsMode.auto, "auto"):
            raise NotImplementedError(
                f"ResultsOptions(mode={self.mode!r}) is not implemented; only ResultsMode.auto exists")
        for name in ("max_results_interval", "fixed_results_interval"):
            value = getattr(self, name)
            if value is not None and not (float(value) > 0 and np.isfinite(float(value))):
                raise OptionsError(f"ResultsOptions({name}={value!r}) must be a positive, finite number of seconds")

    def simulator_options(self, options):
        """`options` with `max_results_interval` applied to the step-size caps."""
        h = self.max_results_interval
        if h is None:
            return options
        cap = lambda old: float(h) if old is None else min(float(old), float(h))  # noqa: E731
        return options.replace(max_minor_step_size=cap(options.max_minor_step_size),
                               max_major_step_length=cap(options.max_major_step_length))

    def resample(self, results: "SimulationResults", t0: float, tf: float) -> "SimulationResults":
        """`results` on the `fixed_results_interval` grid (unchanged without one)."""
        h = self.fixed_results_interval
        if h is None or results.time is None:
            return results
        if not isinstance(results.time, np.ndarray):
            raise OptionsError("ResultsOptions(fixed_results_interval=...) needs a host run (not under jax.jit, "
                               "grad or vmap); resample with jnp.interp on the results instead")
        n = int(np.floor((tf - t0) / h * (1 + 1e-12))) + 1
        grid = t0 + h * np.arange(n)
        outputs = results.query(grid) if results.outputs else results.outputs
        return results._replace(time=grid, outputs=outputs, num_samples=n)


class SimulationStats(NamedTuple):
    """Counts from one run: solver steps (accepted, rejected), major steps, events."""

    accepted_steps: int
    rejected_steps: int
    major_steps: int
    events: int
    event_counts: dict


class SimulationResults(NamedTuple):
    """What `simulate` returns.

    `time` has shape (T,) and each `outputs[name]` shape (T, ...); both are None
    when no `recorded_signals` were given. An event or discrete update appears as
    two samples at the same time (before and after the jump). `context` is the
    final context. `stats` holds step and event counts (host runs only).

    A plain (host) run returns NumPy arrays: `time`, `outputs` and the leaves of
    the final context come from the one array the compiled run hands back
    (`simulation/host_output.py`), and are ready when `simulate` returns.
    `time` and `outputs` are writable copies; the final context's float64 leaves
    are read-only views of that array.
    Under `jax.jit`, `grad` or `vmap` they are JAX arrays.
    """

    context: Any
    time: Any = None
    outputs: Any = None
    parameters: Any = None
    stats: SimulationStats | None = None
    num_samples: Any = None
    # With `record_event_times=True`: {zero-crossing event index: its times} (`event_log.py`); else None.
    event_times: Any = None

    def time_for(self, signal: str):
        self._check_signal(signal)
        return self.time

    def _check_signal(self, signal: str) -> None:
        if self.outputs is None:
            raise ResultsQueryError("this run has no recorded signals; pass recorded_signals={name: port} to simulate")
        if signal not in self.outputs:
            raise ResultsQueryError(f"unknown signal '{signal}': it was not recorded; recorded signals are "
                                    f"{sorted(self.outputs)}")

    def query(self, t, signal: str | None = None):
        """Linear interpolation of recorded signals at times `t` (in range).

        Raises `ResultsQueryError` (a `ValueError`) for a run with no recorded
        signals, an unknown signal, or a time out of the recorded range.
        """
        if self.outputs is None:
            raise ResultsQueryError("this run has no recorded signals; pass recorded_signals={name: port} to simulate")
        time = np.asarray(self.time)
        tq = np.asarray(t, dtype=float)
        if np.any(tq < time[0]) or np.any(tq > time[-1]):
            raise ResultsQueryError(f"query time {t} is out of range: the recorded range is [{time[0]}, {time[-1]}]; "
                                    "query inside it")
        names = [signal] if signal is not None else list(self.outputs)
        out = {}
        for name in names:
            self._check_signal(name)
            values = np.asarray(self.outputs[name])
            flat = values.reshape(len(time), -1)
            cols = [np.interp(tq, time, flat[:, j]) for j in range(flat.shape[1])]
            out[name] = np.stack(cols, axis=-1).reshape(tq.shape + values.shape[1:])
        return out[signal] if signal is not None else out
