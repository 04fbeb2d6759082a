"""The fit tool's measured data (dict or CSV text) and its limits.

The fit itself (loss, exact derivatives, optimiser) is `jaxonomy.optimization.fit_parameters`, run by
`mcp_server.operations.fit_op`.
"""

from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np

from jaxonomy.optimization.fitting import FIT_METHODS

from .errors import ToolError
from .limits import Limits

__all__ = ["FitData", "parse_data", "check_fit_request"]


@dataclasses.dataclass
class FitData:
    time: np.ndarray
    signals: dict[str, np.ndarray]  # "block.port" or "block.port[i]" -> values (N,)


def _csv_data(text: str) -> dict[str, list[float]]:
    rows = list(csv.reader(io.StringIO(text.strip())))
    if len(rows) < 3:
        raise ToolError("the CSV data needs a header row and at least two data rows, e.g. 'time,plant.out_0'")
    header = [h.strip() for h in rows[0]]
    try:
        columns = list(zip(*[[float(x) for x in row] for row in rows[1:] if row]))
    except ValueError as exc:
        raise ToolError(f"the CSV data has a value that is not a number ({exc}); give numbers only below the "
                        "header") from None
    if len(columns) != len(header):
        raise ToolError(f"the CSV header has {len(header)} columns but the rows have {len(columns)}")
    data = {h: list(c) for h, c in zip(header, columns)}
    if "time" not in data and "t" in data:
        data["time"] = data.pop("t")
    return data


def parse_data(data: dict | str, limits: Limits) -> FitData:
    """`{"time": [...], "block.port": [...], ...}` (or `{"time", "signals": {...}}`, or CSV text)."""
    raw = _csv_data(data) if isinstance(data, str) else dict(data)
    if "signals" in raw and isinstance(raw["signals"], dict):
        raw = {"time": raw.get("time"), **raw["signals"]}
    if "time" not in raw or raw["time"] is None:
        raise ToolError("data needs a 'time' list (seconds) and one list per measured signal, e.g. "
                        "{'time': [0, 0.1, ...], 'plant.out_0': [0, 0.09, ...]}")
    t = np.asarray(raw.pop("time"), dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise ToolError("data 'time' must be a list of at least two numbers")
    if len(t) > limits.max_data_points:
        raise ToolError(f"data has {len(t)} samples; the limit is {limits.max_data_points}. Subsample it")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0) or t[0] < 0:
        raise ToolError("data 'time' must be finite, non-negative and non-decreasing")
    if not raw:
        raise ToolError("data has no measured signal; add a list per signal named 'block.port', e.g. 'plant.out_0'")
    signals = {}
    for name, values in raw.items():
        y = np.asarray(values, dtype=float)
        if y.shape != t.shape:
            raise ToolError(f"data signal '{name}' has {y.size} values but 'time' has {t.size}; give one value per "
                            "time (index vector signals as 'block.port[i]')")
        if not np.all(np.isfinite(y)):
            raise ToolError(f"data signal '{name}' has non-finite values; remove those samples")
        signals[name] = y
    return FitData(t, signals)


def check_fit_request(paths: list[str], max_iterations: int, method: str, limits: Limits) -> None:
    """The server's limits on a fit (the fit itself is `jaxonomy.optimization.fit_parameters`)."""
    if not paths:
        raise ToolError("give at least one parameter to fit, as 'block.param', e.g. ['plant.tau']")
    if len(paths) > limits.max_fit_parameters:
        raise ToolError(f"{len(paths)} parameters; the limit is {limits.max_fit_parameters}")
    if not 1 <= max_iterations <= limits.max_fit_iterations:
        raise ToolError(f"max_iterations must be between 1 and {limits.max_fit_iterations}")
    if method not in FIT_METHODS:
        raise ToolError(f"method={method!r} is not known; use one of {', '.join(FIT_METHODS)}")
