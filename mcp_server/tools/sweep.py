"""sweep: one batched simulation over values of one parameter, a table of summaries and one plot."""

from __future__ import annotations

from typing import Annotated, Any

from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from .. import operations
from ..plots import line_plot
from ..schemas import SweepAnswer, SweepRow
from ..summaries import rnd, rnd_list
from ._common import READ_ONLY, ToolError, answer, heavy, session_of, simulate_request, spec_data
from .models import ModelId
from .simulate import summaries_of

__all__ = ["register"]


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def sweep(
        model_id: ModelId,
        parameter: Annotated[str, Field(description="A dynamic parameter 'block.param', e.g. 'damper.c' or "
                                                    "'pid.kp' (for ExpressionODE, a name in its parameters).")],
        values: Annotated[list[Any], Field(description="Values to try (numbers, or arrays of the parameter's "
                                                       "shape), e.g. [0.1, 0.5, 1.0, 2.0].")],
        signals: Annotated[list[str], Field(description="Output ports to summarise, 'block.port'.")],
        ctx: Context,
        stop_time: Annotated[float | None, Field(description="End time in seconds; the model's stop_time when "
                                                             "omitted.", gt=0)] = None,
    ) -> Annotated[CallToolResult, SweepAnswer]:
        """Simulate once per value of one parameter, all values in one batched (vmapped) run. Answers with a
        table of signal summaries per value and one plot; the model itself is not changed."""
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
        rows = []
        for k, value in enumerate(values):
            outputs = {name: outputs_all[name][k] for name in outputs_all}
            rows.append(SweepRow(value=rnd_list(value), signals=summaries_of(t, outputs)))
        first = next(iter(outputs_all))
        series = [(f"{parameter}={rnd_list(v, 3)}", t, outputs_all[first][k]) for k, v in enumerate(values)]
        png = await heavy(ctx, line_plot, series[:10], f"sweep of {parameter}: {first}", what="plot")
        return answer(SweepAnswer(model_id=model_id, parameter=parameter, rows=rows, wall_time_s=rnd(wall, 3)), png)
