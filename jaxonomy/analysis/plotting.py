"""Matplotlib figures of the analysis results (matplotlib is imported only when a plot is made).

Each function takes a system (anything `as_state_space` reads) or the data
returned by the matching analysis function, draws on the given axes or a new
figure, and returns `(figure, axes)`.

```python
from jaxonomy.analysis.plotting import bode_plot
fig, (ax_mag, ax_phase) = bode_plot(lin)
fig.savefig("bode.png")
```
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .frequency import BodeData, NyquistData, PoleZeroMap, bode_data, nyquist_data, pole_zero_map
from .time_response import TimeResponse, step_response

__all__ = ["bode_plot", "nyquist_plot", "step_plot", "pole_zero_plot"]


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is an optional extra
        raise ImportError("plotting needs matplotlib: pip install matplotlib") from exc
    return plt


def _channels(shape: tuple[int, ...]) -> list[tuple[int, int]]:
    return [(i, j) for i in range(shape[1]) for j in range(shape[2])]


def bode_plot(sys_or_data: Any, omega: Any = None, axes=None, label: str | None = None):
    """Magnitude (dB) and phase (deg) against frequency (rad/s, log scale); one curve per channel."""
    data = sys_or_data if isinstance(sys_or_data, BodeData) else bode_data(sys_or_data, omega)
    plt = _pyplot()
    if axes is None:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    else:
        fig = axes[0].figure
    ax_mag, ax_phase = axes
    for i, j in _channels(data.magnitude_db.shape):
        name = label or (f"y{i}/u{j}" if data.magnitude_db.shape[1:] != (1, 1) else None)
        ax_mag.semilogx(data.omega, data.magnitude_db[:, i, j], label=name)
        ax_phase.semilogx(data.omega, data.phase_deg[:, i, j], label=name)
    ax_mag.set_ylabel("magnitude [dB]")
    ax_phase.set_ylabel("phase [deg]")
    ax_phase.set_xlabel("frequency [rad/s]")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    if ax_mag.get_legend_handles_labels()[0]:
        ax_mag.legend()
    return fig, axes


def nyquist_plot(sys_or_data: Any, omega: Any = None, ax=None):
    """The Nyquist curve (positive frequencies solid, their mirror dashed) and the critical point -1."""
    data = sys_or_data if isinstance(sys_or_data, NyquistData) else nyquist_data(sys_or_data, omega)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5)) if ax is None else (ax.figure, ax)
    for i, j in _channels(data.real.shape):
        line, = ax.plot(data.real[:, i, j], data.imag[:, i, j])
        ax.plot(data.real[:, i, j], -data.imag[:, i, j], "--", color=line.get_color())
    ax.plot([-1.0], [0.0], "r+", markersize=12)
    ax.set_xlabel("real")
    ax.set_ylabel("imaginary")
    ax.grid(True, alpha=0.3)
    ax.set_aspect("equal", adjustable="datalim")
    return fig, ax


def step_plot(sys_or_data: Any, t: Any = None, ax=None):
    """Step response of each channel against time."""
    data = sys_or_data if isinstance(sys_or_data, TimeResponse) else step_response(sys_or_data, t)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4)) if ax is None else (ax.figure, ax)
    for i, j in _channels(data.outputs.shape):
        name = f"y{i}/u{j}" if data.outputs.shape[1:] != (1, 1) else None
        ax.plot(data.time, data.outputs[:, i, j], label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("output")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    return fig, ax


def pole_zero_plot(sys_or_data: Any, ax=None):
    """Poles (x) and zeros (o) in the complex plane, with the unit circle for a discrete system."""
    data = sys_or_data if isinstance(sys_or_data, PoleZeroMap) else pole_zero_map(sys_or_data)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5)) if ax is None else (ax.figure, ax)
    ax.plot(data.poles.real, data.poles.imag, "x", markersize=9, label="poles")
    if data.zeros.size:
        ax.plot(data.zeros.real, data.zeros.imag, "o", fillstyle="none", markersize=9, label="zeros")
    if data.dt is not None:
        theta = np.linspace(0, 2 * np.pi, 200)
        ax.plot(np.cos(theta), np.sin(theta), "k:", linewidth=0.8)
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.axvline(0.0, color="k", linewidth=0.5)
    ax.set_xlabel("real")
    ax.set_ylabel("imaginary")
    ax.legend()
    ax.grid(True, alpha=0.3)
    return fig, ax
