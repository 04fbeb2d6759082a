"""Small PNG plots (matplotlib's object API with the Agg canvas: no pyplot, safe in threads)."""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np

from .summaries import downsample

__all__ = ["line_plot", "bode_plot", "MAX_PNG_BYTES"]

MAX_PNG_BYTES = 100_000
_MAX_LINES = 10


def _figure(rows: int = 1, height: float = 3.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, height * rows if rows > 1 else height), dpi=80)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    for dpi in (80, 64, 48):
        buf = io.BytesIO()
        # Fast zlib level: a warm simulate's plot is mostly encoding time; the PNG stays far under the cap.
        fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})
        data = buf.getvalue()
        if len(data) <= MAX_PNG_BYTES:
            return data
    return data


def _lines(ax, t: np.ndarray, name: str, y: np.ndarray, style: str = "-", budget: list | None = None) -> None:
    flat = np.asarray(y, dtype=float).reshape(len(t), -1)
    ts, ys = downsample(t, flat, 800)
    for j in range(min(flat.shape[1], 6)):
        if budget is not None:
            if budget[0] <= 0:
                return
            budget[0] -= 1
        label = name if flat.shape[1] == 1 else f"{name}[{j}]"
        ax.plot(ts, ys[:, j], style, lw=1.4, label=label)


def line_plot(series: Sequence[tuple[str, np.ndarray, np.ndarray]], title: str = "",
              dashed: Sequence[tuple[str, np.ndarray, np.ndarray]] = (), markers:
              Sequence[tuple[str, np.ndarray, np.ndarray]] = ()) -> bytes:
    """PNG of (name, t, y) lines; `dashed` and `markers` (e.g. fitted vs measured) share the axes."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    budget = [_MAX_LINES]
    for name, t, y in markers:
        ts, ys = downsample(np.asarray(t), np.asarray(y), 300)
        ax.plot(ts, ys, ".", ms=3, alpha=0.6, label=name)
    for name, t, y in series:
        _lines(ax, np.asarray(t), name, y, "-", budget)
    for name, t, y in dashed:
        _lines(ax, np.asarray(t), name, y, "--", budget)
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        ax.legend(fontsize=7, loc="best")
    # Fixed margins: tight_layout measured every text box and cost about a third of the plot.
    fig.subplots_adjust(left=0.11, right=0.98, top=0.91 if title else 0.97, bottom=0.15)
    return _png(fig)


def bode_plot(w: np.ndarray, responses: Sequence[tuple[str, np.ndarray]], title: str = "") -> bytes:
    """PNG Bode plot (magnitude in dB and phase in degrees) of complex frequency responses."""
    fig = _figure(rows=2, height=2.2)
    mag_ax = fig.add_subplot(2, 1, 1)
    phase_ax = fig.add_subplot(2, 1, 2, sharex=mag_ax)
    for name, h in responses[:_MAX_LINES]:
        h = np.asarray(h)
        mag_ax.semilogx(w, 20 * np.log10(np.maximum(np.abs(h), 1e-300)), lw=1.4, label=name)
        phase_ax.semilogx(w, np.degrees(np.unwrap(np.angle(h))), lw=1.4)
    mag_ax.set_ylabel("magnitude [dB]")
    phase_ax.set_ylabel("phase [deg]")
    phase_ax.set_xlabel("frequency [rad/s]")
    for ax in (mag_ax, phase_ax):
        ax.grid(True, which="both", alpha=0.3)
    if title:
        mag_ax.set_title(title, fontsize=10)
    if responses:
        mag_ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _png(fig)
