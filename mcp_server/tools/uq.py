"""uncertainty and sensitivity: Monte Carlo statistics of signals and global sensitivity indices.

Both are read-only (the model is not changed, so a failed call leaves the session as it was), bounded by
the server's limits before anything runs (`max_uq_runs` simulations, the session's memory budget for the
recorded values, `max_steps`, `max_wall_time_s`) and answered in well under 4 kB of text plus one small
PNG. The engine work is `jaxonomy.models.uq`; it runs in the worker process when the server has one.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from ..limits import Limits
from ..schemas import _Out
from ._common import READ_ONLY, ToolError, answer, heavy, session_of
from .models import ModelId

__all__ = ["register", "uncertainty_op", "sensitivity_op", "UncertaintyAnswer", "SensitivityAnswer"]

MAX_TEXT_BYTES = 4000  # an answer's JSON text; the failures listed shrink to fit

Distributions = Annotated[dict[str, list[Any]], Field(
    description="{'block.param': [dist, *args]}: uniform low high, normal loc scale, lognormal mu sigma, "
                "triangular low mode high, exponential rate, beta, gamma, weibull, pareto.")]
StopTime = Annotated[float | None, Field(description="End time, s; default the model's.", gt=0)]


class UncertaintyAnswer(_Out):
    model_id: str
    n_samples: int
    n_failed: int
    failures: dict[str, str] = Field(description="Sample index -> reason (first 10).")
    signals: dict[str, Any]
    wall_time_s: float


class SensitivityAnswer(_Out):
    model_id: str
    method: str
    quantity: str
    n_runs: int
    ranking: list[str]
    indices: dict[str, Any]
    quantity_mean: float | None
    quantity_std: float | None
    wall_time_s: float


def _budget(limits: Limits):
    from jaxonomy.models.uq import StudyBudget

    # Recorded values held at once: a quarter of the session's memory budget (float64).
    return StudyBudget(max_runs=limits.max_uq_runs, max_stored_values=limits.element_budget // 4,
                       max_steps=limits.max_steps, wall_time_s=limits.max_wall_time_s,
                       max_stop_time=limits.max_stop_time, max_signals=min(8, limits.max_signals))


def _timed(fn, *args, **kwargs) -> dict:
    import time

    start = time.perf_counter()
    out = fn(*args, **kwargs)
    out["wall_time_s"] = round(time.perf_counter() - start, 3)
    return out


def _model(spec: dict, limits: Limits) -> dict:
    """The process's compiled model of the spec's structure (shared with the other tools) and its context."""
    from ..operations import model_for

    model, context, parsed, _ = model_for(spec, limits.max_compiled_per_session)
    return dict(spec=parsed, model=model, context=context)


def uncertainty_op(spec: dict, request: dict, limits: Limits) -> dict:
    """Plain data in and out (runs in the worker process): `jaxonomy.models.uq.uncertainty_study`."""
    from jaxonomy.models.uq import uncertainty_study

    return _timed(uncertainty_study, budget=_budget(limits), **_model(spec, limits), **request)


def sensitivity_op(spec: dict, request: dict, limits: Limits) -> dict:
    """Plain data in and out (runs in the worker process): `jaxonomy.models.uq.sensitivity_study`."""
    from jaxonomy.models.uq import sensitivity_study

    return _timed(sensitivity_study, budget=_budget(limits), **_model(spec, limits), **request)


uncertainty_op.__jaxonomy_worker__ = True
sensitivity_op.__jaxonomy_worker__ = True


def _check_parameters(parameters: dict, limits: Limits) -> None:
    if not parameters:
        raise ToolError("give at least one uncertain parameter, e.g. parameters={'msd.k': ['uniform', 1.5, 2.5]}")
    if len(parameters) > limits.max_fit_parameters:
        raise ToolError(f"{len(parameters)} parameters; the limit is {limits.max_fit_parameters}. Use fewer")


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def uncertainty(
        model_id: ModelId,
        parameters: Distributions,
        signals: Annotated[list[str], Field(description="Outputs 'block.port' or 'block.port[i]'.")],
        ctx: Context,
        n_samples: Annotated[int, Field(ge=2, description="Runs.")] = 256,
        sampler: Literal["lhs", "iid", "sobol", "halton"] = "lhs",
        stop_time: StopTime = None,
        seed: int = 0,
    ) -> Annotated[CallToolResult, UncertaintyAnswer]:
        """Monte Carlo over parameter distributions, runs batched: per signal the final value's mean, std,
        5/50/95 % quantiles, the mean's peak, the largest std; failed runs by index; a band plot."""
        session = session_of(ctx)
        spec = session.model(model_id).spec
        _check_parameters(parameters, session.limits)
        if n_samples > session.limits.max_uq_runs:
            raise ToolError(f"n_samples={n_samples} is above the limit of {session.limits.max_uq_runs} runs; "
                            "use fewer")
        request = dict(parameters=dict(parameters), signals=list(signals), n_samples=n_samples, sampler=sampler,
                       stop_time=stop_time, seed=seed)
        out = await heavy(ctx, uncertainty_op, spec.model_dump(mode="json"), request, session.limits,
                          what="uncertainty study")
        failures = {str(k): v for k, v in out["failures"].items()}
        result = UncertaintyAnswer(model_id=model_id, n_samples=out["n_samples"], n_failed=out["n_failed"],
                                   failures=failures, signals=out["signals"], wall_time_s=out["wall_time_s"])
        while failures and len(result.model_dump_json(exclude_none=True)) > MAX_TEXT_BYTES:
            failures.popitem()  # the count stays in n_failed; the first indices are kept
            result = result.model_copy(update={"failures": dict(failures)})
        return answer(result, out["png"])

    @server.tool(annotations=READ_ONLY)
    async def sensitivity(
        model_id: ModelId,
        parameters: Distributions,
        signal: Annotated[str, Field(description="Output 'block.port' or 'block.port[i]'.")],
        ctx: Context,
        statistic: Literal["final", "max", "min", "mean", "peak_to_peak", "overshoot_percent"] = "final",
        method: Literal["sobol", "morris"] = "sobol",
        n_samples: Annotated[int, Field(ge=16, description="Sobol N: N(d+2) runs.")] = 256,
        n_trajectories: Annotated[int, Field(ge=2, description="Morris r: r(d+1) runs.")] = 20,
        stop_time: StopTime = None,
        seed: int = 0,
    ) -> Annotated[CallToolResult, SensitivityAnswer]:
        """Which parameters drive one number (statistic of signal per run): Sobol indices S1, ST with
        95 % intervals, or Morris mu_star, sigma; a ranking and a bar chart."""
        session = session_of(ctx)
        spec = session.model(model_id).spec
        _check_parameters(parameters, session.limits)
        d = len(parameters)
        runs = n_samples * (d + 2) if method == "sobol" else n_trajectories * (d + 1)
        if runs > session.limits.max_uq_runs:
            raise ToolError(f"{method} with {d} parameters needs {runs} runs; the limit is "
                            f"{session.limits.max_uq_runs}. Lower n_samples / n_trajectories")
        request = dict(parameters=dict(parameters), signal=signal, statistic=statistic, method=method,
                       n_samples=n_samples, n_trajectories=n_trajectories, stop_time=stop_time, seed=seed)
        out = await heavy(ctx, sensitivity_op, spec.model_dump(mode="json"), request, session.limits,
                          what="sensitivity study")
        return answer(SensitivityAnswer(model_id=model_id, method=out["method"], quantity=out["quantity"],
                                        n_runs=out["n_runs"], ranking=out["ranking"], indices=out["indices"],
                                        quantity_mean=out["quantity_mean"], quantity_std=out["quantity_std"],
                                        wall_time_s=out["wall_time_s"]), out["png"])
