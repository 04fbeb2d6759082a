"""sweep: one batched simulation over values of one parameter, a table of summaries and one plot."""

from __future__ import annotations

import time
from typing import Annotated, Any

import numpy as np
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from jaxonomy.framework.errors import JaxonomyError, SimulationError, StaticParameterError

from ..plots import line_plot
from ..runner import check_stop_time, prepare, simulator_options
from ..schemas import SweepAnswer, SweepRow
from ..summaries import rnd, rnd_list
from ._common import READ_ONLY, ToolError, answer, heavy, session_of
from .models import ModelId
from .simulate import summaries_of

__all__ = ["register"]


def _run_sweep(session, spec, parameter: str, values: list, signals: list[str], stop_time: float):
    import jaxonomy as jx

    check_stop_time(stop_time, session.limits)
    prepared = prepare(session, spec, signals)
    diagram, context = prepared.diagram, prepared.context
    try:
        diagram.resolve_parameter_path(parameter)
    except StaticParameterError:
        raise ToolError(f"'{parameter}' is static (it shapes the model), so it cannot be swept in one batch; "
                        "set_parameters and simulate once per value instead") from None
    except JaxonomyError as exc:
        raise ToolError(f"cannot sweep '{parameter}': {exc}") from None
    ref = np.asarray(context.parameters[parameter])
    batch = np.asarray(values, dtype=float)
    if batch.shape[1:] != ref.shape:
        raise ToolError(f"'{parameter}' has shape {list(ref.shape)}; give one value of that shape per sweep point "
                        f"(got values of shape {list(batch.shape[1:])})")
    # The batch starts from the diagram's defaults: hand it every current value and initial state.
    current = {path: value for path, value in context.parameters.items() if path != parameter}
    view = diagram.with_parameters(current)
    n = len(batch)
    initial = {}
    for path, leaf in diagram.leaf_paths().items():
        x = context[leaf.system_id].continuous_state
        if x is not None:
            initial[path] = np.broadcast_to(np.asarray(x), (n,) + np.shape(x))
    grid = np.linspace(0.0, stop_time, 401)
    options = simulator_options(spec, session.limits, stop_time=stop_time)
    start = time.perf_counter()
    try:
        res = jx.simulate_batch(view, (0.0, stop_time), {parameter: batch}, options,
                                recorded_signals=prepared.signals, initial_states=initial, time_grid=grid)
    except SimulationError as exc:
        raise ToolError(f"{str(exc).split('; adjust')[0]}; narrow the range of values, shorten stop_time, or "
                        "loosen rtol/atol") from None
    return res, time.perf_counter() - start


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
        res, wall = await heavy(ctx, _run_sweep, session, spec, parameter, list(values), list(signals), t_end,
                                what="sweep")
        rows = []
        for k, value in enumerate(values):
            outputs = {name: res.outputs[name][k] for name in res.outputs}
            rows.append(SweepRow(value=rnd_list(value), signals=summaries_of(res.time, outputs)))
        first = next(iter(res.outputs))
        series = [(f"{parameter}={rnd_list(v, 3)}", res.time, res.outputs[first][k]) for k, v in enumerate(values)]
        png = await heavy(ctx, line_plot, series[:10], f"sweep of {parameter}: {first}", what="plot")
        return answer(SweepAnswer(model_id=model_id, parameter=parameter, rows=rows, wall_time_s=rnd(wall, 3)), png)
