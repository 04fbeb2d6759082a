"""simulate and get_signal: run a model, answer with summaries and one small plot, serve detail on demand."""

from __future__ import annotations

import re
from typing import Annotated, Literal

import numpy as np
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from .. import operations
from ..plots import line_plot
from ..schemas import SignalData, SignalSummary, SimulationAnswer
from ..summaries import downsample, rnd, rnd_list, summarize_signal
from ._common import ADDITIVE, READ_ONLY, ToolError, answer, heavy, session_of, simulate_request, spec_data
from .models import ModelId

__all__ = ["register", "summaries_of"]

Solver = Literal["auto", "dopri5", "tsit5", "rk4", "bdf"]


def summaries_of(time: np.ndarray, outputs: dict[str, np.ndarray]) -> dict[str, SignalSummary]:
    out: dict[str, SignalSummary] = {}
    for name, values in outputs.items():
        for key, summary in summarize_signal(name, time, values).items():
            out[key] = SignalSummary(**summary)
    return out


def _signal_values(record, signal: str) -> tuple[str, np.ndarray]:
    """The recorded values of `signal`, or of one component with the suffix `[i]`."""
    match = re.fullmatch(r"(.+)\[(\d+(?:,\d+)*)\]", signal.strip())
    name, index = (match.group(1), tuple(int(i) for i in match.group(2).split(","))) if match else (signal, None)
    if name not in record.outputs:
        raise ToolError(f"signal '{name}' was not recorded in run '{record.run_id}'; recorded signals are "
                        f"{', '.join(record.outputs)}. Simulate again with signals=[...] to record others")
    values = record.outputs[name]
    if index is not None:
        try:
            values = values[(slice(None), *index)]
        except IndexError:
            raise ToolError(f"signal '{name}' has shape {values.shape[1:]} per sample; index {list(index)} is out "
                            "of range") from None
    return name, values


def register(server: MCPServer) -> None:
    @server.tool(annotations=ADDITIVE)
    async def simulate(
        model_id: ModelId,
        ctx: Context,
        stop_time: Annotated[float | None, Field(description="End time in seconds (from 0); the model's stop_time "
                                                             "when omitted.", gt=0)] = None,
        signals: Annotated[list[str] | None, Field(
            description="Output ports to record, 'block.port' (or just 'block' for all its outputs); every block "
                        "output (up to the limit) when omitted.")] = None,
        solver: Annotated[Solver | None, Field(description="ODE solver; 'bdf' for stiff models. The model's "
                                                           "solver when omitted.")] = None,
        plot: Annotated[bool, Field(description="Attach one small PNG plot of the recorded signals.")] = True,
    ) -> Annotated[CallToolResult, SimulationAnswer]:
        """Simulate a model. Answers with a run_id, per-signal summaries (final, min, max, mean, and
        settling_time, overshoot_percent, rise_time when the signal settled), the events that fired and the
        solver's step count; get_signal(run_id, ...) returns the samples. Same structure, new parameter
        values: no recompilation."""
        session = session_of(ctx)
        entry = session.model(model_id)
        spec = entry.spec
        t_end = float(stop_time if stop_time is not None else spec.stop_time)
        out = await heavy(ctx, operations.simulate_op, spec_data(spec), simulate_request(session.limits, {
            "stop_time": t_end, "signals": list(signals) if signals else None, "solver": solver}))
        record = session.add_run(model_id, out["time"], out["outputs"])
        result = SimulationAnswer(
            run_id=record.run_id, model_id=model_id, stop_time=t_end,
            signals=summaries_of(out["time"], out["outputs"]), events=out["event_counts"],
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
        run_id: Annotated[str, Field(description="The run_id returned by simulate, e.g. 'r3'.")],
        signal: Annotated[str, Field(description="A recorded signal 'block.port', or one component of a vector "
                                                 "signal as 'block.port[i]'.")],
        ctx: Context,
        t_start: Annotated[float | None, Field(description="Only samples at or after this time.")] = None,
        t_end: Annotated[float | None, Field(description="Only samples at or before this time.")] = None,
        max_points: Annotated[int, Field(description="At most this many samples (downsampled, keeping "
                                                     "extremes).", ge=2)] = 200,
    ) -> Annotated[CallToolResult, SignalData]:
        """Samples of one recorded signal of a run, downsampled to max_points."""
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
        return answer(SignalData(run_id=run_id, signal=signal, time=[rnd(x) for x in ts], values=rnd_list(ys),
                                 points=len(ts), total_points=int(mask.sum())))
