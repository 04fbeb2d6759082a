"""`SimulationResults` and helpers to read them."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["SimulationResults", "SimulationStats"]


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
    (`simulation/host_output.py`; float64 ones are read-only views of it), and
    are ready when `simulate` returns.
    Under `jax.jit`, `grad` or `vmap` they are JAX arrays.
    """

    context: Any
    time: Any = None
    outputs: Any = None
    parameters: Any = None
    stats: SimulationStats | None = None
    num_samples: Any = None

    def time_for(self, signal: str):
        self._check_signal(signal)
        return self.time

    def _check_signal(self, signal: str) -> None:
        if self.outputs is None:
            raise KeyError("this run recorded no signals; pass recorded_signals={name: port} to simulate")
        if signal not in self.outputs:
            raise KeyError(f"signal '{signal}' was not recorded; recorded signals are {sorted(self.outputs)}")

    def query(self, t, signal: str | None = None):
        """Linear interpolation of recorded signals at times `t` (in range)."""
        if self.outputs is None:
            raise KeyError("this run recorded no signals; pass recorded_signals={name: port} to simulate")
        time = np.asarray(self.time)
        tq = np.asarray(t, dtype=float)
        if np.any(tq < time[0]) or np.any(tq > time[-1]):
            raise ValueError(f"query time outside the recorded range [{time[0]}, {time[-1]}]")
        names = [signal] if signal is not None else list(self.outputs)
        out = {}
        for name in names:
            self._check_signal(name)
            values = np.asarray(self.outputs[name])
            flat = values.reshape(len(time), -1)
            cols = [np.interp(tq, time, flat[:, j]) for j in range(flat.shape[1])]
            out[name] = np.stack(cols, axis=-1).reshape(tq.shape + values.shape[1:])
        return out[signal] if signal is not None else out
