"""Signals played back from data: `DataSource` (CSV, .npy, .npz files, or inline samples) and
`SimulationResultsSource`.

The output is a function of time computed from the samples (zero-order hold
or linear interpolation). Each switch of a zero-order-hold output is an event
the solver stops at: for evenly spaced samples (starting at t >= 0) a periodic
update on the absolute clock lands on the sample times exactly; otherwise a
zero crossing on the sample index locates them by bisection.

Files are read through `file_reader` when it is set (the MCP server sets a reader that allows
only its data directories, regular files and a size limit: mcp_server/files.py); plain Python
use leaves it unset and reads any path the process can read.
"""

from __future__ import annotations

import contextvars
import io
import os
from typing import Any, Callable

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import block_error as _error

__all__ = ["DataSource", "SimulationResultsSource", "file_reader"]

#: How DataSource reads `file_name`: None reads the path directly; a function path -> bytes enforces a
#: policy (it raises an OSError saying why a path may not be read).
file_reader: contextvars.ContextVar[Callable[[str], bytes] | None] = contextvars.ContextVar(
    "jaxonomy_data_file_reader", default=None)

INTERPOLATIONS = ("zero_order_hold", "linear")
EXTRAPOLATIONS = ("hold", "zero", "nan")


def _read_table(block: LeafSystem, file_name: str, header_as_first_row: bool) -> tuple[np.ndarray, list[str]]:
    """The file's numeric table (rows = samples) and its column names ('' when unnamed)."""
    reader = file_reader.get()
    ext = os.path.splitext(file_name)[1].lower()
    source: Any = file_name
    if reader is not None:
        try:
            source = io.BytesIO(reader(file_name))
        except OSError as exc:
            raise _error(block, f"file_name={file_name!r}: {exc}") from None
    elif not os.path.exists(file_name):
        raise _error(block, f"file_name={file_name!r} does not exist")
    try:
        if ext == ".npy":
            table = np.load(source, allow_pickle=False)
            names: list[str] = []
        elif ext == ".npz":
            with np.load(source, allow_pickle=False) as archive:
                keys = list(archive.keys())
                arrays = [np.asarray(archive[k]) for k in keys]
            if len(arrays) == 1:
                table, names = arrays[0], []
            else:
                if any(a.ndim != 1 or a.shape != arrays[0].shape for a in arrays):
                    raise _error(block, f"file_name={file_name!r}: an .npz with several arrays must hold 1-D "
                                        f"columns of equal length (one per key); got shapes "
                                        f"{[a.shape for a in arrays]}")
                table, names = np.stack(arrays, axis=1), keys
        elif ext in (".csv", ".txt", ""):
            if isinstance(source, str):
                with open(source, "rb") as f:
                    source = io.BytesIO(f.read())
            text = source.getvalue().decode("utf-8")
            names = []
            if header_as_first_row:
                names = [n.strip().strip('"') for n in text.split("\n", 1)[0].strip().split(",")]
            table = np.genfromtxt(io.StringIO(text), delimiter=",", skip_header=1 if header_as_first_row else 0,
                                  dtype=float)
        else:
            raise _error(block, f"file_name={file_name!r} has extension {ext!r}; use .csv, .npy or .npz")
    except ParameterError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise _error(block, f"file_name={file_name!r} could not be read: {exc}") from None
    return _checked_table(block, f"file_name={file_name!r}", table), names


def _checked_table(block: LeafSystem, what: str, table: Any) -> np.ndarray:
    try:
        table = np.asarray(table, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise _error(block, f"{what} is not a table of numbers ({exc}); give rows of equal length") from None
    if table.ndim == 1:
        table = table[:, None]
    if table.ndim != 2 or table.shape[0] == 0:
        raise _error(block, f"{what} holds an array of shape {table.shape}; expected a 2-D "
                            "table with one row per sample")
    if np.isnan(table).any():
        row = int(np.argwhere(np.isnan(table))[0][0])
        raise _error(block, f"{what}: row {row} has a missing or non-numeric value "
                            "(set header_as_first_row=True if the first row holds column names)")
    return table


def _columns(block: LeafSystem, name: str, spec: Any, names: list[str], n_columns: int) -> list[int]:
    """Column indices for a spec: an int, a name, "2", "1:3" (end excluded), "0,2", "a,b" or a list."""
    def one(item) -> int:
        if isinstance(item, (int, np.integer)):
            index = int(item)
        else:
            text = str(item).strip()
            if text in names:
                return names.index(text)
            try:
                index = int(text)
            except ValueError:
                known = f"; the columns are {names}" if names else " (the file has no column names)"
                raise _error(block, f"{name}={spec!r}: no column {text!r}{known}") from None
        if not -n_columns <= index < n_columns:
            raise _error(block, f"{name}={spec!r}: column {index} is out of range; the file has {n_columns} columns")
        return index % n_columns

    if isinstance(spec, (list, tuple, np.ndarray)):
        return [one(item) for item in spec]
    if isinstance(spec, str) and ":" in spec:
        parts = spec.split(":")
        try:
            bounds = [int(p) if p.strip() else None for p in parts]
        except ValueError:
            raise _error(block, f"{name}={spec!r} is not a slice of column indices like '1:3'") from None
        picked = list(range(n_columns))[slice(*bounds)]
        if not picked:
            raise _error(block, f"{name}={spec!r} selects no column; the file has {n_columns} columns")
        return picked
    if isinstance(spec, str) and "," in spec:
        return [one(item) for item in spec.split(",")]
    return [one(spec)]


class _SampledSignal(LeafSystem):
    """Output y(t) from strictly increasing `times` and `values` (rows), with events at the switches."""

    def _declare_samples(self, times: np.ndarray, values: np.ndarray, interpolation: str, extrapolation: str,
                         jumps: np.ndarray | None = None) -> None:
        self._interpolation, self._extrapolation = interpolation, extrapolation
        self.declare_dynamic_parameter("sample_times", times)
        self.declare_dynamic_parameter("sample_values", values)
        self.declare_output_port(self._output, requires_inputs=False)
        steps = np.diff(times)
        uniform = (jumps is None and times.size >= 2 and times[0] >= 0 and np.all(steps > 0)
                   and np.max(np.abs(steps - steps[0])) <= 1e-9 * steps[0])
        if uniform:
            # Ticks on the sample grid (absolute clock): the solver stops at every sample time exactly.
            self.declare_discrete_state(default_value=jnp.zeros((), jnp.int64))
            self.declare_periodic_update(lambda t, s, **p: jnp.searchsorted(p["sample_times"], t, side="right"),
                                         period=float(steps[0]), offset=float(times[0]), absolute_time=True)
        elif interpolation == "zero_order_hold" or jumps is not None:
            # The guard counts the switches passed so far: every sample (held output) or every jump.
            counts = jnp.asarray(np.cumsum(np.ones(times.size) if jumps is None else jumps), float)

            def switch_guard(t, s, sample_times, **p):
                k = jnp.searchsorted(sample_times, t, side="right")
                return jnp.where(k > 0, counts[jnp.maximum(k - 1, 0)], -1.0)

            self.declare_zero_crossing(switch_guard, direction="edge_detection", name="sample_switch")

    def _output(self, time, state, sample_times, sample_values, **params):
        n = sample_times.shape[0]
        k = jnp.searchsorted(sample_times, time, side="right") - 1  # last sample at or before t
        j = jnp.clip(k, 0, n - 1)
        value = sample_values[j]
        if self._interpolation == "linear" and n >= 2:
            i = jnp.clip(k, 0, n - 2)
            span = sample_times[i + 1] - sample_times[i]
            frac = jnp.clip((time - sample_times[i]) / jnp.where(span > 0, span, 1.0), 0.0, 1.0)
            frac = jnp.reshape(frac, (1,) * (sample_values.ndim - 1))
            inside = sample_values[i] + frac * (sample_values[i + 1] - sample_values[i])
            value = jnp.where((k >= 0) & (k <= n - 2), inside, value)
        if self._extrapolation != "hold":
            fill = 0.0 if self._extrapolation == "zero" else jnp.nan
            outside = (time < sample_times[0]) | (time > sample_times[-1])
            value = jnp.where(outside, fill, value)
        return value


@block_info(
    category="data",
    summary="Plays back columns of a CSV, .npy or .npz file (or of inline samples) as a signal of time.",
    description=(
        "Reads a table with one row per sample. Times come from the column time_column when "
        "time_samples_as_column is true, else they are k * sampling_interval. The output is the column(s) "
        "in data_columns (or the single column), held ('zero_order_hold') or linearly interpolated between "
        "samples; a single column gives a scalar, several a vector. Outside the samples: 'hold' the end "
        "value, 'zero' or 'nan'. Columns are given by index or, with a header row (or .npz keys), by name: "
        "'2', '1:3' (end excluded), '1,3', 'x,y' or a list. Switches of a held output are events. Instead "
        "of a file, data gives the table inline (a list of rows, with column_names for names). Over MCP, "
        "files are read only from the server's data directories (none unless configured)."
    ),
    parameters={
        "file_name": ParamDoc("Path of the .csv, .npy or .npz file (or give data).", type="str"),
        "data": ParamDoc("The table inline, one row per sample, e.g. [[0, 1.0], [1, 2.5]] (instead of a "
                         "file).", type="array"),
        "column_names": ParamDoc("Names of the inline data's columns, e.g. ['time', 'value'].", type="array"),
        "data_columns": ParamDoc("Columns to output.", type="str"),
        "column": ParamDoc("A single column to output; overrides data_columns when given.", type="str"),
        "extrapolation": ParamDoc("Output outside the sampled times.", choices=EXTRAPOLATIONS),
        "header_as_first_row": "The first CSV row holds column names.",
        "interpolation": ParamDoc("Between samples.", choices=INTERPOLATIONS),
        "sampling_interval": ParamDoc("Time between rows when the times are not a column.", unit="s"),
        "time_column": ParamDoc("Column holding the sample times (with time_samples_as_column).", type="str"),
        "time_samples_as_column": "Read the sample times from time_column (else use sampling_interval).",
    },
    outputs=[PortDoc("out_0", "The selected column(s) at time t.", shape="() or (n_columns,)")],
    mcp=True,
    example="DataSource('data.csv', data_columns='1:3', time_samples_as_column=True)",
    example_args={"file_name": "data.csv"},
)
class DataSource(_SampledSignal):
    def __init__(self, file_name=None, data_columns="1", column=None, extrapolation="hold", header_as_first_row=False,
                 interpolation="zero_order_hold", sampling_interval=1.0, time_column="0",
                 time_samples_as_column=False, data=None, column_names=None, **kwargs):
        super().__init__(**kwargs)
        if interpolation not in INTERPOLATIONS:
            raise _error(self, f"interpolation={interpolation!r} is not one of {list(INTERPOLATIONS)}")
        if extrapolation not in EXTRAPOLATIONS:
            raise _error(self, f"extrapolation={extrapolation!r} is not one of {list(EXTRAPOLATIONS)}")
        if (file_name is None) == (data is None):
            raise _error(self, "give either file_name (a .csv, .npy or .npz file) or data (the rows inline), "
                               "not both" if data is not None else "give file_name (a .csv, .npy or .npz file) "
                               "or data (the rows inline, e.g. [[0, 1.0], [1, 2.5]])")
        if data is not None:
            table = _checked_table(self, "data", resolve(data))
            names = [str(n) for n in (column_names or [])]
            if names and len(names) != table.shape[1]:
                raise _error(self, f"column_names has {len(names)} names for {table.shape[1]} columns of data")
            file_name = ""
        else:
            file_name = os.fspath(resolve(file_name))
            table, names = _read_table(self, file_name, bool(header_as_first_row))
        n_rows, n_cols = table.shape
        spec_name, spec = ("column", column) if column is not None else ("data_columns", data_columns)
        cols = _columns(self, spec_name, spec, names, n_cols)
        if time_samples_as_column:
            (tcol,) = _columns(self, "time_column", time_column, names, n_cols)
            times = table[:, tcol]
            if not np.all(np.diff(times) > 0):
                bad = int(np.argmin(np.diff(times) > 0))
                raise _error(self, f"time_column={time_column!r} must be strictly increasing; row {bad + 1} has "
                                   f"t={float(times[bad + 1])!r} after t={float(times[bad])!r}")
        else:
            dt = float(resolve(sampling_interval))
            if not dt > 0:
                raise _error(self, f"sampling_interval={sampling_interval!r} must be positive")
            times = np.arange(n_rows) * dt
        values = table[:, cols[0]] if len(cols) == 1 else table[:, cols]
        self.declare_static_parameters(file_name=file_name, interpolation=interpolation, extrapolation=extrapolation)
        self._declare_samples(times, values, interpolation, extrapolation)


@block_info(
    category="data",
    summary="Plays back a signal recorded in a SimulationResults.",
    description=(
        "y(t) = the recorded signal, linearly interpolated (or held with 'zero_order_hold') between the "
        "recorded times and held outside them. A jump in the recording (two samples at one time) is "
        "reproduced as a jump at that time and located as an event."
    ),
    parameters={
        "results": "A SimulationResults with recorded signals.",
        "signal_name": ParamDoc("Name of the recorded signal to play back.", type="str"),
        "interpolation": ParamDoc("Between samples.", choices=("linear", "zero_order_hold")),
    },
    outputs=[PortDoc("out_0", "The recorded signal at time t.", shape="shape of one recorded sample")],
    mcp=False,
    example="SimulationResultsSource(results, 'y')",
    example_args={},
)
class SimulationResultsSource(_SampledSignal):
    def __init__(self, results, signal_name, interpolation="linear", **kwargs):
        super().__init__(**kwargs)
        if interpolation not in ("linear", "zero_order_hold"):
            raise _error(self, f"interpolation={interpolation!r} is not one of ['linear', 'zero_order_hold']")
        outputs = getattr(results, "outputs", None)
        if not outputs:
            raise _error(self, "results has no recorded signals; simulate with recorded_signals={name: port}")
        if signal_name not in outputs:
            raise _error(self, f"signal_name={signal_name!r} was not recorded; the recorded signals are "
                               f"{sorted(outputs)}")
        times = np.asarray(results.time, dtype=float)
        values = np.asarray(outputs[signal_name])
        if values.dtype.kind not in "biuf":
            raise _error(self, f"signal {signal_name!r} is not numeric (dtype {values.dtype})")
        values = values.astype(float)
        if times.size < 1 or np.any(np.diff(times) < 0):
            raise _error(self, "results.time must be non-decreasing and non-empty")
        self.declare_static_parameters(signal_name=signal_name, interpolation=interpolation)
        # All rows are kept: "the last row at or before t" is the value after a jump, and the segment
        # leading up to a jump ends at the value before it.
        jumps = None
        if interpolation == "linear":
            jumps = np.r_[False, np.diff(times) == 0]
        self._declare_samples(times, values, interpolation, "hold", jumps=jumps)
