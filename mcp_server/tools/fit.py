"""fit_parameters: fit dynamic parameters to measured data with exact gradients through the simulation."""

from __future__ import annotations

from typing import Annotated, Any, Literal

import anyio
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from jaxonomy.models import edit

from .. import operations
from ..fitting import check_fit_request, parse_data
from ..plots import line_plot
from ..schemas import FitAnswer
from ..summaries import rnd, rnd_list
from ._common import DESTRUCTIVE, ToolError, answer, heavy, light, session_of, simulate_request, spec_data
from .models import ModelId

__all__ = ["register"]


def _apply(spec, values: dict[str, Any]):
    for path, value in values.items():
        block, _, name = path.rpartition(".")
        spec, _ = edit.set_parameters(spec, block, {name: value})
    return spec


class _Outcome:
    """fit_op's answer with attribute access."""

    def __init__(self, data: dict):
        self.__dict__.update(data)


def register(server: MCPServer) -> None:
    @server.tool(annotations=DESTRUCTIVE)
    async def fit_parameters(
        model_id: ModelId,
        parameters: Annotated[list[str], Field(
            description="'block.param', e.g. ['plant.K', 'plant.tau'] (ExpressionODE: its 'parameters' keys).")],
        data: Annotated[dict[str, Any] | str, Field(
            description="Measurements {'time': [...], 'block.port': [...], ...} (signal names as in simulate), or "
                        "CSV text with a 'time' column; simulated from 0 to the last time.")],
        ctx: Context,
        bounds: Annotated[dict[str, list[float | None]] | None, Field(
            description="[lower, upper] per parameter, null for none, e.g. {'plant.tau': [0.01, null]}.")] = None,
        max_iterations: Annotated[int, Field(description="L-BFGS-B iterations at most.", ge=1)] = 200,
        apply: Annotated[bool, Field(description="Write the fitted values into the model.")] = False,
        method: Annotated[Literal["auto", "least_squares", "lbfgs"], Field(
            description="'least_squares' (exact Jacobian, fewest simulations), 'lbfgs' (reverse mode, many "
                        "parameters); 'auto': least_squares up to 8 values.")] = "auto",
    ) -> Annotated[CallToolResult, FitAnswer]:
        """Fit parameters so simulated signals match data (mean squared error; exact derivatives through the
        simulation, bounds). Answers with the fitted values, initial, loss_initial, loss_final, iterations,
        simulations, converged, and a before/after plot."""
        session = session_of(ctx)
        entry = session.model(model_id)
        spec = entry.spec
        parsed = parse_data(data, session.limits)

        def progress(simulations: int, best: float) -> None:  # called in the worker thread
            try:
                anyio.from_thread.run(ctx.report_progress, simulations, None, f"{simulations} simulations, "
                                      f"best loss {best:.4g}")
            except Exception:  # noqa: BLE001 - progress is best effort (the call may be gone)
                pass

        check_fit_request(list(parameters), max_iterations, method, session.limits)
        request = simulate_request(session.limits, {
            "parameters": list(parameters), "time": parsed.time, "data": parsed.signals, "bounds": bounds,
            "max_iterations": max_iterations, "method": method})
        # In a thread (not the worker process): the progress callback reaches the client from there.
        outcome = await heavy(ctx, lambda: _Outcome(operations.fit_op(spec_data(spec), request, progress)),
                              what="fit")
        applied = False
        if apply:
            async with entry.lock:
                if entry.spec is not spec:
                    raise ToolError("the model changed while fitting; fit again, or set the values with "
                                    "set_parameters")
                entry.replace(await light(_apply, spec, outcome.values))
            applied = True
        markers = [(f"{n} (data)", parsed.time, v) for n, v in parsed.signals.items()]
        before = [(f"{n} before", parsed.time, v) for n, v in outcome.predictions_initial.items()]
        after = [(f"{n} fitted", parsed.time, v) for n, v in outcome.predictions_final.items()]
        png = await heavy(ctx, line_plot, after, f"fit: loss {outcome.loss_initial:.3g} -> "
                          f"{outcome.loss_final:.3g}", before, markers, what="plot")
        result = FitAnswer(
            model_id=model_id, parameters={k: rnd_list(v) for k, v in outcome.values.items()},
            initial={k: rnd_list(v) for k, v in outcome.initial.items()},
            loss_initial=rnd(outcome.loss_initial), loss_final=rnd(outcome.loss_final),
            iterations=outcome.iterations, simulations=outcome.simulations, converged=outcome.converged,
            applied=applied, method=outcome.method, wall_time_s=rnd(outcome.wall_time_s, 3),
        )
        return answer(result, png)
