"""Uncertainty and sensitivity studies of a model spec, in plain data (what the MCP tools call).

With `spec` the PID loop of transcripts/uq_pid_overshoot.jsonl (tests/mcp/test_uq_tools.py runs these
calls through the tools):

```python
from jaxonomy.models.uq import sensitivity_study, uncertainty_study
out = uncertainty_study(spec, {"msd.k": ["uniform", 1.5, 2.5]}, ["msd.out_0[0]"], n_samples=128, stop_time=10.0)
out["signals"]["msd.out_0[0]"]["final"]          # {"mean", "std", "q05", "q50", "q95"} over the runs
out = sensitivity_study(spec, {"msd.c": ["uniform", 0.2, 0.8], "msd.k": ["uniform", 1.5, 2.5]},
                        "pos.out_0", "overshoot_percent", method="sobol", n_samples=256, stop_time=10.0)
out["indices"]["msd.k"]                          # {"S1", "ST", "S1_ci", "ST_ci"}
```

A distribution is written `[name, *positional arguments]` as in `jaxonomy.uq`: `["uniform", low, high]`,
`["normal", loc, scale]`, `["lognormal", mu, sigma]`, `["triangular", low, mode, high]`,
`["exponential", rate]`, `["beta", alpha, beta]`, `["gamma", shape, scale]`, `["weibull", shape, scale]`,
`["pareto", scale, alpha]`. Every run is bounded by a `StudyBudget` (runs, stored values, solver steps,
wall time), checked before anything runs; errors name the argument and what to change.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np

from ..framework.errors import JaxonomyError, StaticParameterError
from ..uq import distributions as _d
from .build import find_output_port
from .runtime import CompiledModel
from .spec import ModelSpec

__all__ = ["StudyBudget", "DISTRIBUTIONS", "STATISTICS", "parse_distribution", "uncertainty_study",
           "sensitivity_study", "quantity_of_interest"]

DISTRIBUTIONS = {"uniform": _d.Uniform, "normal": _d.Normal, "lognormal": _d.LogNormal,
                 "triangular": _d.Triangular, "exponential": _d.Exponential, "beta": _d.Beta, "gamma": _d.Gamma,
                 "weibull": _d.Weibull, "pareto": _d.Pareto}
_N_ARGS = {"uniform": 2, "normal": 2, "lognormal": 2, "triangular": 3, "exponential": 1, "beta": 2, "gamma": 2,
           "weibull": 2, "pareto": 2}
STATISTICS = ("final", "max", "min", "mean", "peak_to_peak", "overshoot_percent")
_GRID_POINTS = 201
_SIGNAL_RE = re.compile(r"^(?P<port>[^\[\]]+?)(?:\[(?P<index>\d+)\])?$")


@dataclasses.dataclass(frozen=True)
class StudyBudget:
    """What one study may use: `max_runs` simulations, `max_stored_values` float64 values of recorded
    signals held at once, `max_steps` solver steps per run, `wall_time_s` per run, `max_stop_time`
    seconds of simulated time, `chunk_size` members per batched run (one compiled shape)."""

    max_runs: int = 8192
    max_stored_values: int = 32 * 2**20
    max_steps: int = 200_000
    wall_time_s: float | None = 120.0
    max_stop_time: float = 1e6
    max_signals: int = 8
    chunk_size: int = 512


def parse_distribution(path: str, value: Any) -> _d.Distribution:
    """`["normal", 1.0, 0.1]` -> `Normal(1.0, 0.1)`; ValueError naming `parameters['path']` otherwise."""
    where = f"parameters['{path}']"
    if not isinstance(value, (list, tuple)) or not value or not isinstance(value[0], str):
        raise ValueError(f"{where} must be [distribution, *arguments], e.g. [\"uniform\", 1.0, 2.0] or "
                         f"[\"normal\", 1.0, 0.1]; got {value!r:.80}")
    name = value[0].lower()
    if name not in DISTRIBUTIONS:
        raise ValueError(f"{where}: unknown distribution '{value[0]:.40}'; use one of {', '.join(DISTRIBUTIONS)}")
    args = list(value[1:])
    if len(args) != _N_ARGS[name] or not all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                             for a in args):
        fields = [f.name for f in dataclasses.fields(DISTRIBUTIONS[name]) if f.name != "kind"]
        raise ValueError(f"{where}: {name} takes {_N_ARGS[name]} numbers ({', '.join(fields)}), got {args!r:.80}")
    try:
        return DISTRIBUTIONS[name](*(float(a) for a in args))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _spec(spec: Any) -> ModelSpec:
    return spec if isinstance(spec, ModelSpec) else ModelSpec.model_validate(spec)


def _options(spec: ModelSpec, budget: StudyBudget, stop_time: float):
    from ..simulation.options import SimulatorOptions

    max_step = spec.solver.max_step or 2.0 ** math.floor(math.log2(stop_time / 400.0))
    return SimulatorOptions(ode_solver_method=spec.solver.method, rtol=spec.solver.rtol, atol=spec.solver.atol,
                            max_steps=budget.max_steps, wall_time_limit=budget.wall_time_s,
                            max_minor_step_size=max_step)


def _stop_time(spec: ModelSpec, stop_time: float | None, budget: StudyBudget) -> float:
    t = float(spec.stop_time if stop_time is None else stop_time)
    if not 0 < t <= budget.max_stop_time:
        raise ValueError(f"stop_time must be in (0, {budget.max_stop_time:g}] s, got {t:g}")
    return t


def _distributions(diagram, context, parameters: Any) -> dict:
    if not isinstance(parameters, dict) or not parameters:
        raise ValueError("parameters must name at least one 'block.param' with a distribution, e.g. "
                         "{\"msd.k\": [\"uniform\", 1.5, 2.5]}")
    dists = {}
    for path, value in parameters.items():
        try:
            diagram.resolve_parameter_path(path)
        except StaticParameterError:
            raise ValueError(f"parameters['{path}'] is static (it shapes the model) and cannot vary per run; "
                             "choose a dynamic parameter") from None
        except JaxonomyError as exc:
            raise ValueError(f"parameters['{path}']: {exc}") from None
        if np.shape(context.parameters[path]) != ():
            raise ValueError(f"parameters['{path}'] has shape {list(np.shape(context.parameters[path]))}; only "
                             "scalar parameters take a distribution (split the array into scalar parameters)")
        dists[path] = parse_distribution(path, value)
    return dists


def _signals(diagram, refs: Any, budget: StudyBudget) -> tuple[dict, list[tuple[str, str, int | None]]]:
    """(recorded {port ref: port}, [(name, port ref, component or None)])."""
    if isinstance(refs, str):
        refs = [refs]
    if not refs:
        raise ValueError("signals must name at least one output, e.g. [\"plant.out_0\"] or [\"msd.out_0[0]\"]")
    if len(refs) > budget.max_signals:
        raise ValueError(f"{len(refs)} signals; the limit is {budget.max_signals}. Ask for fewer")
    recorded, chosen = {}, []
    for ref in refs:
        match = _SIGNAL_RE.match(str(ref).strip())
        if not match:
            raise ValueError(f"signal '{ref:.60}' must look like 'block.port' or 'block.port[i]'")
        base = match["port"]
        recorded[base] = find_output_port(diagram, base)
        chosen.append((str(ref).strip(), base, None if match["index"] is None else int(match["index"])))
    return recorded, chosen


def _setup(spec: Any, model: CompiledModel | None, context: Any, parameters: Any):
    """(parsed spec, the diagram with the spec's other values, the distributions, a batch runner that
    starts every member from the spec's initial states). `model` / `context`: a `CompiledModel` of the
    spec's structure and its context for the spec (a cached model reuses its compiled programs)."""
    from ..simulation.batch import simulate_batch

    spec = _spec(spec)
    model = model or CompiledModel(spec)
    context = context if context is not None else model.context_for(spec)
    diagram = model.diagram
    dists = _distributions(diagram, context, parameters)
    view = diagram.with_parameters({p: v for p, v in context.parameters.items() if p not in dists})
    states = {}
    for path, leaf in diagram.leaf_paths().items():
        x = context[leaf.system_id].continuous_state
        if x is not None:
            states[path] = np.asarray(x)

    def runner(diagram, t_span, param_batches, **kwargs):
        n = len(next(iter(param_batches.values())))
        initial = {p: np.broadcast_to(x, (n,) + x.shape) for p, x in states.items()}
        return simulate_batch(diagram, t_span, param_batches=param_batches, initial_states=initial, **kwargs)

    return spec, view, dists, runner


def _component(values: np.ndarray, name: str, index: int | None) -> np.ndarray:
    """(N, T) of one signal from (N, T, ...) outputs; a vector signal needs its index."""
    flat = values.reshape(values.shape[0], values.shape[1], -1)
    if index is None:
        if flat.shape[2] != 1:
            raise ValueError(f"signal '{name}' has {flat.shape[2]} components; pick one, e.g. '{name}[0]'")
        index = 0
    if index >= flat.shape[2]:
        raise ValueError(f"signal '{name}': component {index} does not exist (it has {flat.shape[2]})")
    return flat[:, :, index]


def quantity_of_interest(y: np.ndarray, statistic: str) -> np.ndarray:
    """One number per run from (N, T) samples on the time grid: "final", "max", "min", "mean" (over the
    grid), "peak_to_peak", or "overshoot_percent" (the peak beyond the final value in the direction of
    the change from the start, in percent of that change; 0 without a change)."""
    if statistic == "final":
        return y[:, -1]
    if statistic == "max":
        return y.max(axis=1)
    if statistic == "min":
        return y.min(axis=1)
    if statistic == "mean":
        return y.mean(axis=1)
    if statistic == "peak_to_peak":
        return y.max(axis=1) - y.min(axis=1)
    if statistic == "overshoot_percent":
        change = y[:, -1] - y[:, 0]
        beyond = np.where(change >= 0, y.max(axis=1) - y[:, -1], y[:, -1] - y.min(axis=1))
        safe = np.where(np.abs(change) > 0, np.abs(change), 1.0)
        return np.where(np.abs(change) > 0, np.maximum(beyond, 0.0) / safe * 100.0, 0.0)
    raise ValueError(f"statistic must be one of {', '.join(STATISTICS)}, got {statistic!r:.40}")


def _check_budget(n_runs: int, n_values_per_run: int, budget: StudyBudget, what: str) -> None:
    if n_runs > budget.max_runs:
        raise ValueError(f"{what} needs {n_runs} runs; the limit is {budget.max_runs}. Use fewer samples "
                         "(n_samples / n_trajectories) or fewer parameters")
    held = n_runs * n_values_per_run
    if held > budget.max_stored_values:
        raise ValueError(f"{what} would hold {held:.3g} recorded values; the limit is "
                         f"{budget.max_stored_values:.3g}. Use fewer samples, signals or a shorter stop_time")


def _r(x: Any, digits: int = 4) -> Any:
    """Rounded to `digits` significant digits (JSON-friendly)."""
    if isinstance(x, (list, tuple)):
        return [_r(v, digits) for v in x]
    x = float(x)
    return float(f"{x:.{digits}g}") if math.isfinite(x) else None


def uncertainty_study(spec: Any, parameters: dict, signals: list[str], n_samples: int = 256,
                      stop_time: float | None = None, sampler: str = "lhs", seed: int = 0,
                      budget: StudyBudget = StudyBudget(), plot: bool = True, *,
                      model: CompiledModel | None = None, context: Any = None) -> dict:
    """Run `n_samples` draws of `parameters` ({"block.param": distribution}) and summarise `signals`
    over the successful runs. Returns `{"n_samples", "n_failed", "failures": {index: reason} (first
    10), "sampler", "signals": {name: {"final": {mean, std, q05, q50, q95}, "mean_peak": {value,
    time}, "std_max": {value, time}}}, "png": bytes | None}` (the PNG: the first signal's mean with its
    5-95 % band over time). Failed runs are reported by sample index and left out of the statistics."""
    from ..uq.plots import plot_percentile_bands
    from ..uq.propagation import propagate_uncertainty

    spec, diagram, dists, runner = _setup(spec, model, context, parameters)
    t_end = _stop_time(spec, stop_time, budget)
    recorded, chosen = _signals(diagram, signals, budget)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 2:
        raise ValueError(f"n_samples must be an integer >= 2, got {n_samples!r}")
    _check_budget(n_samples, _GRID_POINTS * 4 * len(recorded), budget, "this study")
    grid = np.linspace(0.0, t_end, _GRID_POINTS)
    result = propagate_uncertainty(diagram, (0.0, t_end), dists, n_samples, recorded, sampler=sampler,
                                   key=int(seed), options=_options(spec, budget, t_end), time_grid=grid,
                                   chunk_size=min(budget.chunk_size, n_samples), percentiles=(5.0, 50.0, 95.0),
                                   batch_runner=runner)
    out_signals = {}
    if result.n_succeeded:
        for name, base, index in chosen:
            mean = _component(result.mean[base][None], name, index)[0]
            std = _component(result.std[base][None], name, index)[0]
            pct = _component(result.percentiles[base], name, index)
            peak, widest = int(np.argmax(np.abs(mean))), int(np.argmax(std))
            out_signals[name] = {
                "final": {"mean": _r(mean[-1]), "std": _r(std[-1]), "q05": _r(pct[0, -1]), "q50": _r(pct[1, -1]),
                          "q95": _r(pct[2, -1])},
                "mean_peak": {"value": _r(mean[peak]), "time": _r(grid[peak])},
                "std_max": {"value": _r(std[widest]), "time": _r(grid[widest])},
            }
    png = None
    if plot and result.n_succeeded:
        name, base, index = chosen[0]
        png = plot_percentile_bands(result, base, component=index, size=(4.0, 2.6), dpi=72)
    failures = dict(list(result.failures.items())[:10])
    return {"n_samples": result.n_samples, "n_failed": result.n_failed,
            "failures": {int(k): str(v)[:120] for k, v in failures.items()}, "sampler": sampler,
            "stop_time": t_end, "signals": out_signals, "png": png}


def sensitivity_study(spec: Any, parameters: dict, signal: str, statistic: str = "final", method: str = "sobol",
                      n_samples: int = 256, n_trajectories: int = 20, levels: int = 4,
                      stop_time: float | None = None, seed: int = 0, budget: StudyBudget = StudyBudget(),
                      plot: bool = True, *, model: CompiledModel | None = None, context: Any = None) -> dict:
    """Global sensitivity of one quantity (`statistic` of `signal` per run, see `quantity_of_interest`)
    to `parameters` ({"block.param": distribution}).

    - `method="sobol"`: Saltelli matrices from a scrambled Sobol sequence (n_samples (d + 2) runs),
      Jansen's estimators, 95 % bootstrap intervals: `indices[p] = {"S1", "ST", "S1_ci", "ST_ci"}`.
    - `method="morris"`: `n_trajectories` (d + 1) runs on a `levels` grid: `{"mu_star", "sigma", "mu"}`
      (effects per unit of the parameter's quantile, i.e. over its whole range).

    Returns `{"method", "quantity", "n_runs", "indices", "ranking" (most influential first),
    "quantity_mean", "quantity_std", "png"}`."""
    from ..uq.batching import chunked_runner
    from ..uq.morris import morris_screening
    from ..uq.plots import plot_indices
    from ..uq.sobol import sobol_indices

    spec, diagram, dists, runner = _setup(spec, model, context, parameters)
    t_end = _stop_time(spec, stop_time, budget)
    recorded, chosen = _signals(diagram, [signal], budget)
    name, base, index = chosen[0]
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(STATISTICS)}, got {statistic!r:.40}")
    d = len(dists)
    if method == "sobol":
        if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 16:
            raise ValueError(f"n_samples must be an integer >= 16 (a power of 2 is best), got {n_samples!r}")
        n_runs = n_samples * (d + 2)
    elif method == "morris":
        if isinstance(n_trajectories, bool) or not isinstance(n_trajectories, int) or n_trajectories < 2:
            raise ValueError(f"n_trajectories must be an integer >= 2, got {n_trajectories!r}")
        n_runs = n_trajectories * (d + 1)
    else:
        raise ValueError(f"method must be 'sobol' or 'morris', got {method!r:.40}")
    _check_budget(n_runs, _GRID_POINTS * 4, budget, f"{method} with {d} parameters")
    grid = np.linspace(0.0, t_end, _GRID_POINTS)
    seen: list[np.ndarray] = []

    def qoi(results) -> np.ndarray:
        values = quantity_of_interest(_component(np.asarray(results.outputs[base]), name, index), statistic)
        seen.append(values)
        return values

    common = dict(options=_options(spec, budget, t_end), recorded_signals=recorded, key=int(seed),
                  batch_runner=chunked_runner(budget.chunk_size, time_grid=grid, runner=runner))
    if method == "sobol":
        raw = sobol_indices(diagram, (0.0, t_end), dists, qoi, n_samples, n_bootstrap=200, sampling="sobol",
                            **common)
        indices = {p: {"S1": _r(v["first_order"], 3), "ST": _r(v["total_order"], 3),
                       "S1_ci": _r(v["first_order_ci"], 3), "ST_ci": _r(v["total_order_ci"], 3)}
                   for p, v in raw.items()}
        order = sorted(raw, key=lambda p: -raw[p]["total_order"])
        bars = {p: {"first_order": raw[p]["first_order"], "total_order": raw[p]["total_order"],
                    "first_order_ci": raw[p]["first_order_ci"], "total_order_ci": raw[p]["total_order_ci"]}
                for p in raw}
        keys = ("first_order", "total_order")
    else:
        if isinstance(levels, bool) or not isinstance(levels, int) or levels < 4 or levels % 2:
            raise ValueError(f"levels must be an even integer >= 4, got {levels!r}")
        raw = morris_screening(diagram, (0.0, t_end), dists, qoi, n_trajectories, levels, **common)
        indices = {p: {k: _r(v[k], 4) for k in ("mu_star", "sigma", "mu")} for p, v in raw.items()}
        order = sorted(raw, key=lambda p: -raw[p]["mu_star"])
        bars, keys = raw, ("mu_star", "sigma")
    y = np.concatenate(seen)
    png = plot_indices(bars, keys=keys, size=(4.0, 2.6), dpi=72, title=f"{statistic} of {name}") if plot else None
    return {"method": method, "quantity": f"{statistic} of {name}", "n_runs": int(y.size), "indices": indices,
            "ranking": order, "quantity_mean": _r(y.mean()), "quantity_std": _r(y.std()), "stop_time": t_end,
            "png": png}
