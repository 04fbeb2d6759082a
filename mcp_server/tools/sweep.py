"""sweep: one batched simulation over values of one parameter, a table of summaries and one plot."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from .. import operations
from ..plots import line_plot
from ..schemas import SignalSummary, SweepAnswer
from ..summaries import rnd, rnd_list
from ._common import READ_ONLY, ToolError, answer, heavy, session_of, simulate_request, spec_data
from .models import ModelId
from .simulate import summaries_of

__all__ = ["register", "sweep_table"]

# The summary's numbers (not jump_times, a list; not crossing_time, which needs simulate's thresholds).
Statistic = Literal[tuple(f for f in SignalSummary.model_fields if f not in ("jump_times", "crossing_time",
                                                                            "nonfinite"))]
DEFAULT_STATISTICS = ("final", "min", "max", "peak_time", "overshoot_percent", "settling_time", "rise_time")


def sweep_table(time, outputs_all: dict, n_values: int, statistics: tuple[str, ...]) -> dict:
    """{signal: {statistic: [one per value]}} from the batched outputs (columns: a 50-value sweep in ~3 kB
    where one summary per row took 12 kB); a statistic undefined for every value is left out."""
    columns: dict[str, dict[str, list]] = {}
    for k in range(n_values):
        summaries = summaries_of(time, {name: outputs_all[name][k] for name in outputs_all})
        for signal, summary in summaries.items():
            column = columns.setdefault(signal, {stat: [None] * n_values for stat in statistics})
            for stat in statistics:
                column[stat][k] = getattr(summary, stat)
    return {signal: {stat: col for stat, col in cols.items() if any(v is not None for v in col)}
            for signal, cols in columns.items()}


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def sweep(
        model_id: ModelId,
        parameter: Annotated[str, Field(description="A dynamic parameter 'block.param', e.g. 'damper.c' or "
                                                    "'pid.kp' (for ExpressionODE, a name in its parameters).")],
        values: Annotated[list[Any], Field(description="Values to try (numbers, or arrays of the parameter's "
                                                       "shape), e.g. [0.1, 0.5, 1.0, 2.0].")],
        signals: Annotated[list[str], Field(description="Signals to summarise, as in simulate.")],
        ctx: Context,
        stop_time: Annotated[float | None, Field(description="End time, s; default the model's.", gt=0)] = None,
        statistics: Annotated[list[Statistic] | None, Field(
            description="Columns; default final, min, max, peak_time, overshoot_percent, settling_time, "
                        "rise_time.")] = None,
    ) -> Annotated[CallToolResult, SweepAnswer]:
        """Simulate once per value of one parameter, all values in one batched (vmapped) run. Answers with
        values and a table {signal: {statistic: [one per value]}}, and one plot; the model is not changed."""
        session = session_of(ctx)
        spec = session.model(model_id).spec
        if not values:
            raise ToolError("give at least one value to sweep")
        if len(values) > session.limits.max_sweep_values:
            raise ToolError(f"{len(values)} values; the limit is {session.limits.max_sweep_values}. Use fewer")
        if not signals:
            raise ToolError("give the signals to summarise, e.g. signals=['plant.out_0']")
        t_end = float(stop_time if stop_time is not None else spec.stop_time)
        out = await heavy(ctx, operations.sweep_op, spec_data(spec), simulate_request(session.limits, {
            "parameter": parameter, "values": list(values), "signals": list(signals), "stop_time": t_end}),
            what="sweep")
        t, outputs_all, wall = out["time"], out["outputs"], out["wall_time_s"]
        table = sweep_table(t, outputs_all, len(values), tuple(statistics or DEFAULT_STATISTICS))
        first = next(iter(outputs_all))
        series = [(f"{parameter}={rnd_list(v, 3)}", t, outputs_all[first][k]) for k, v in enumerate(values)]
        png = await heavy(ctx, line_plot, series[:10], f"sweep of {parameter}: {first}", what="plot")
        return answer(SweepAnswer(model_id=model_id, parameter=parameter, values=[rnd_list(v) for v in values],
                                  table=table, wall_time_s=rnd(wall, 3)), png)
