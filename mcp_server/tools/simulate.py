"""simulate and get_signal: run a model, answer with summaries and one small plot, serve detail on demand."""

from __future__ import annotations

import re
from typing import Annotated

import numpy as np
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from .. import operations
from ..plots import line_plot
from jaxonomy.models.runtime import signal_values
from jaxonomy.models.spec import SolverSpec

from ..schemas import Comparison, SignalData, SignalSummary, SimulationAnswer
from ..summaries import downsample, rnd, rnd_list, statistics, summarize_signal
from ._common import ADDITIVE, READ_ONLY, ToolError, answer, heavy, session_of, simulate_request, spec_data
from .models import ModelId

__all__ = ["register", "summaries_of"]

Solver = SolverSpec.model_fields["method"].annotation  # the spec's solver names, one list


def summaries_of(time: np.ndarray, outputs: dict[str, np.ndarray],
                 levels: dict[str, float] | None = None) -> dict[str, SignalSummary]:
    out: dict[str, SignalSummary] = {}
    for name, values in outputs.items():
        for key, summary in summarize_signal(name, time, values, levels=levels).items():
            out[key] = SignalSummary(**summary)
    return out


def _signal_values(record, signal: str) -> tuple[str, np.ndarray]:
    """The recorded values of `signal`, or of one component with the suffix `[i]` (a signal of one value is
    the same with or without `[0]`)."""
    signal = signal.strip()
    if signal in record.outputs:
        return signal, signal_values(np.asarray(record.outputs[signal]), ())
    match = re.fullmatch(r"(.+)\[(\d+(?:,\d+)*)\]", signal)
    name, index = (match.group(1), tuple(int(i) for i in match.group(2).split(","))) if match else (signal, None)
    if name not in record.outputs and f"{name}[0]" in record.outputs and index in (None, (0,)):
        return name, np.asarray(record.outputs[f"{name}[0]"])
    if name not in record.outputs:
        raise ToolError(f"signal '{name}' was not recorded in run '{record.run_id}'; recorded signals are "
                        f"{', '.join(record.outputs)}. Simulate again with signals=[...] to record others")
    values = np.asarray(record.outputs[name])
    if index is not None:
        try:
            values = signal_values(values, index)
        except IndexError:
            raise ToolError(f"signal '{name}' has shape {values.shape[1:]} per sample; index {list(index)} is out "
                            "of range") from None
    return name, values


def register(server: MCPServer) -> None:
    @server.tool(annotations=ADDITIVE)
    async def simulate(
        model_id: ModelId,
        ctx: Context,
        stop_time: Annotated[float | None, Field(description="End time, s; default the model's.", gt=0)] = None,
        signals: Annotated[list[str] | None, Field(
            description="Outputs to record: 'block.port', or 'block' for all its outputs; default all (up to the "
                        "limit).")] = None,
        solver: Annotated[Solver | None, Field(description="'bdf' for stiff models; default the model's.")] = None,
        plot: Annotated[bool, Field(description="Attach a small PNG plot.")] = True,
        thresholds: Annotated[dict[str, float] | None, Field(
            description="{signal: level}: its summary gets crossing_time, when it first reaches the level.")] = None,
    ) -> Annotated[CallToolResult, SimulationAnswer]:
        """Simulate a model. Answers with run_id, the events fired, steps, and per signal, over every sample:
        final, min, max, mean, rms, std, peak_time, jumps/jump_times, crossing_time (with thresholds), and
        once settled start_time, settling_time, overshoot_percent, rise_time. A signal is 'block.port', a
        component 'block.port[i]', in every tool. New values never recompile."""
        session = session_of(ctx)
        entry = session.model(model_id)
        spec = entry.spec
        t_end = float(stop_time if stop_time is not None else spec.stop_time)
        out = await heavy(ctx, operations.simulate_op, spec_data(spec), simulate_request(session.limits, {
            "stop_time": t_end, "signals": list(signals) if signals else None, "solver": solver}))
        record = session.add_run(model_id, out["time"], out["outputs"])
        result = SimulationAnswer(
            run_id=record.run_id, model_id=model_id, stop_time=t_end,
            signals=summaries_of(out["time"], out["outputs"], thresholds), events=out["event_counts"],
            event_times={name: rnd_list(times) for name, times in out["event_times"].items()},
            steps=out["steps"], rejected_steps=out["rejected_steps"], samples=len(out["time"]),
            wall_time_s=rnd(out["wall_time_s"], 3), recompiled=out["recompiled"],
        )
        png = b""
        if plot:
            series = [(name, out["time"], values) for name, values in out["outputs"].items()]
            png = await heavy(ctx, line_plot, series, f"{spec.name} ({record.run_id})", what="plot")
        return answer(result, png)

    @server.tool(annotations=READ_ONLY)
    async def get_signal(
        run_id: Annotated[str, Field(description="From simulate, e.g. 'r3'.")],
        signal: Annotated[str, Field(description="'block.port' or 'block.port[i]'.")],
        ctx: Context,
        t_start: Annotated[float | None, Field(description="Window start.")] = None,
        t_end: Annotated[float | None, Field(description="Window end.")] = None,
        max_points: Annotated[int, Field(description="Samples returned at most (extremes kept).", ge=2)] = 200,
    ) -> Annotated[CallToolResult, SignalData]:
        """Samples of a recorded signal in [t_start, t_end], downsampled to max_points, and statistics (min,
        max, mean, rms, std) of every sample in the window."""
        session = session_of(ctx)
        if max_points > session.limits.max_points:
            raise ToolError(f"max_points={max_points} is above the limit of {session.limits.max_points}; ask for "
                            "fewer points or a narrower [t_start, t_end]")
        record = session.run(run_id)
        name, values = _signal_values(record, signal)
        t = record.time
        mask = np.ones(len(t), dtype=bool)
        if t_start is not None:
            mask &= t >= t_start
        if t_end is not None:
            mask &= t <= t_end
        if not mask.any():
            raise ToolError(f"no samples in [{t_start}, {t_end}]; the run covers [{rnd(t[0])}, {rnd(t[-1])}]")
        ts, ys = downsample(t[mask], values[mask], max_points)
        stats = statistics(t[mask], values[mask]) if np.ndim(values) == 1 else None
        return answer(SignalData(run_id=run_id, signal=signal, time=[rnd(x) for x in ts], values=rnd_list(ys),
                                 points=len(ts), total_points=int(mask.sum()), statistics=stats))

    @server.tool(annotations=READ_ONLY)
    async def compare_signals(
        run_id: Annotated[str, Field(description="From simulate, e.g. 'r3'.")],
        signal: Annotated[str, Field(description="'block.port' or 'block.port[i]'.")],
        ctx: Context,
        reference: Annotated[str | None, Field(
            description="A signal of the run, or 'r2:block.port' of another.")] = None,
        data: Annotated[dict[str, list[float]] | None, Field(
            description="Or samples {'time': [...], 'values': [...]}.")] = None,
        t_start: Annotated[float | None, Field(description="Window start.")] = None,
        t_end: Annotated[float | None, Field(description="Window end.")] = None,
    ) -> Annotated[CallToolResult, Comparison]:
        """signal - reference without pulling samples: rms_difference, max_abs_difference (and its time),
        mean_difference, reference_rms; the reference interpolated at the signal's times."""
        session = session_of(ctx)
        record = session.run(run_id)
        name, y = _signal_values(record, signal)
        if np.ndim(y) != 1:
            raise ToolError(f"signal '{signal}' is a vector; name one component, e.g. '{name}[0]'")
        t = np.asarray(record.time)
        if (reference is None) == (data is None):
            raise ToolError("give either reference='block.port' (a recorded signal) or data={'time': [...], "
                            "'values': [...]}")
        if reference is not None:
            other, ref_name = record, reference
            if ":" in reference:
                other_id, ref_name = reference.split(":", 1)
                other = session.run(other_id.strip())
            _, r = _signal_values(other, ref_name)
            if np.ndim(r) != 1:
                raise ToolError(f"reference '{reference}' is a vector; name one component, e.g. '{ref_name}[0]'")
            tr = np.asarray(other.time)
        else:
            if set(data) != {"time", "values"} or len(data["time"]) != len(data["values"]) or len(data["time"]) < 2:
                raise ToolError("data must be {'time': [...], 'values': [...]} with the same number (>= 2) of each")
            tr, r = np.asarray(data["time"], dtype=float), np.asarray(data["values"], dtype=float)
            if np.any(np.diff(tr) < 0) or not (np.all(np.isfinite(tr)) and np.all(np.isfinite(r))):
                raise ToolError("data 'time' must be finite and non-decreasing, and 'values' finite")
        lo = max(t_start if t_start is not None else -np.inf, tr[0])
        hi = min(t_end if t_end is not None else np.inf, tr[-1])
        mask = (t >= lo) & (t <= hi)
        if not mask.any():
            raise ToolError(f"no samples of '{signal}' in [{rnd(lo)}, {rnd(hi)}], where the reference is defined")
        ts = t[mask]
        same_times = len(tr) == len(t) and np.array_equal(tr, t)  # same run: sample by sample, events too
        ref = r[mask] if same_times else _interp(ts, tr, r)
        diff = y[mask] - ref
        stats_diff, stats_ref = statistics(ts, diff), statistics(ts, ref)
        k = int(np.argmax(np.abs(diff)))
        return answer(Comparison(
            run_id=run_id, signal=signal, reference=reference or "data", rms_difference=stats_diff["rms"],
            max_abs_difference=rnd(abs(diff[k])), time_of_max_difference=rnd(ts[k]),
            mean_difference=stats_diff["mean"], reference_rms=stats_ref["rms"], points=int(mask.sum())))


def _interp(t: np.ndarray, tr: np.ndarray, r: np.ndarray) -> np.ndarray:
    """`r(tr)` at times `t`; at a repeated time of `tr` (an event) the value after it."""
    right = np.searchsorted(tr, t, side="right")
    exact = (right > 0) & (tr[np.clip(right - 1, 0, len(tr) - 1)] == t)
    out = np.interp(t, tr, r)
    out[exact] = r[right[exact] - 1]
    return out
