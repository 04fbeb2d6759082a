"""Parameter fitting with exact gradients through the simulation.

The loss is the mean squared error between the simulated signals
(interpolated at the data times) and the data, averaged over signals. Its
derivatives come from JAX through `simulate` (never finite differences):
the residuals' Jacobian in forward mode for a trust-region least-squares
fit (SciPy's `least_squares`, few simulations), or the loss gradient in
reverse mode for L-BFGS-B when there are many parameters. Both handle
bounds. Parameters are optimised in units of their starting value, so gains
of 100 and time constants of 0.01 are equally easy.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxonomy.framework.errors import JaxonomyError, StaticParameterError
from jaxonomy.models.spec import ModelSpec

from .errors import ToolError
from .limits import Limits
from .runner import default_max_step, prepare, simulator_options

__all__ = ["FitData", "FitOutcome", "parse_data", "fit_parameters"]


@dataclasses.dataclass
class FitData:
    time: np.ndarray
    signals: dict[str, np.ndarray]  # "block.port" or "block.port[i]" -> values (N,)


@dataclasses.dataclass
class FitOutcome:
    values: dict[str, Any]  # path -> fitted value (float or nested list)
    initial: dict[str, Any]
    loss_initial: float
    loss_final: float
    iterations: int
    simulations: int
    converged: bool
    wall_time_s: float
    predictions_initial: dict[str, np.ndarray]
    predictions_final: dict[str, np.ndarray]
    method: str = ""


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


def _split_component(name: str) -> tuple[str, tuple[int, ...]]:
    match = re.fullmatch(r"(.+)\[(\d+(?:,\d+)*)\]", name)
    if not match:
        return name, ()
    return match.group(1), tuple(int(i) for i in match.group(2).split(","))


METHODS = ("auto", "least_squares", "lbfgs")


def fit_parameters(session, spec: ModelSpec, paths: list[str], data: FitData,
                   bounds: dict[str, list] | None, max_iterations: int, method: str = "auto",
                   on_evaluation: Callable[[int, float], None] | None = None) -> FitOutcome:
    """Fit dynamic parameters `paths` of `spec` to `data` (runs in a worker thread).

    `method`: "least_squares" (trust-region Gauss-Newton on the residuals with their exact forward-mode
    Jacobian: the fewest simulations), "lbfgs" (L-BFGS-B on the loss with its exact gradient, reverse mode
    for many parameters), or "auto" (least_squares for up to 8 parameter values, else lbfgs).
    `on_evaluation(simulations, best_loss)` is called after each simulation (progress reports).
    """
    import scipy.optimize

    limits = session.limits
    start = time.perf_counter()
    if not paths:
        raise ToolError("give at least one parameter to fit, as 'block.param', e.g. ['plant.tau']")
    if len(paths) > limits.max_fit_parameters:
        raise ToolError(f"{len(paths)} parameters; the limit is {limits.max_fit_parameters}")
    if not 1 <= max_iterations <= limits.max_fit_iterations:
        raise ToolError(f"max_iterations must be between 1 and {limits.max_fit_iterations}")
    if method not in METHODS:
        raise ToolError(f"method={method!r} is not known; use one of {', '.join(METHODS)}")
    stop = float(data.time[-1])
    if not stop > 0:
        raise ToolError("the data must span a positive time (its last time is 0)")
    signal_names = {n: _split_component(n) for n in data.signals}
    prepared = prepare(session, spec, sorted({base for base, _ in signal_names.values()}))
    diagram, context = prepared.diagram, prepared.context

    initial, shapes = {}, {}
    for path in paths:
        try:
            diagram.resolve_parameter_path(path)
        except StaticParameterError:
            raise ToolError(f"'{path}' is a static parameter (it shapes the model) and cannot be fitted; fit the "
                            "dynamic parameters (describe_block lists the block's parameters)") from None
        except JaxonomyError as exc:
            raise ToolError(f"cannot fit '{path}': {exc}") from None
        value = np.asarray(context.parameters[path], dtype=float)
        initial[path], shapes[path] = value, value.shape
    theta0 = np.concatenate([initial[p].ravel() for p in paths])
    scale = np.where(np.abs(theta0) > 1e-12, np.abs(theta0), 1.0)
    box = _bounds(paths, shapes, bounds or {}, scale)
    lower = np.array([-np.inf if lo is None else lo for lo, _ in box])
    upper = np.array([np.inf if hi is None else hi for _, hi in box])
    if method == "auto":
        method = "least_squares" if theta0.size <= 8 else "lbfgs"
    # Forward mode compiles faster and costs one tangent per parameter: best for a few parameters.
    mode = "forward" if method == "least_squares" or theta0.size <= 8 else "reverse"

    t_data = jnp.asarray(data.time)
    measured = {n: jnp.asarray(v) for n, v in data.signals.items()}
    key = ("fit", tuple(paths), tuple(sorted(signal_names)), mode, len(t_data), default_max_step(stop))
    evaluate = prepared.functions.get(key)
    if evaluate is None:
        extra = {"diff_mode": "forward"} if mode == "forward" else {"enable_autodiff": True}
        options = simulator_options(spec, limits, stop_time=stop, max_steps=min(limits.max_steps, 50_000),
                                    buffer_length=4096, **extra)
        evaluate = _loss_function(diagram, prepared.signals, paths, shapes, signal_names, mode, options)
        prepared.functions[key] = evaluate
    tracker = _Tracker(evaluate, (jnp.asarray(scale), context, jnp.asarray(stop), t_data, measured),
                       deadline=start + limits.max_wall_time_s * 0.8, on_evaluation=on_evaluation)
    z0 = np.clip(theta0 / scale, lower, upper)
    converged = False
    try:
        if method == "least_squares":
            result = scipy.optimize.least_squares(tracker.residuals, z0, jac=tracker.jacobian, bounds=(lower, upper),
                                                  method="trf", x_scale="jac", max_nfev=max_iterations)
            iterations, converged = int(result.njev), bool(result.status > 0)
            label = f"trust-region least squares with the exact Jacobian ({mode}-mode JAX)"
        else:
            result = scipy.optimize.minimize(tracker.value_and_grad, z0, jac=True, method="L-BFGS-B", bounds=box,
                                             options={"maxiter": max_iterations, "maxfun": 4 * max_iterations})
            iterations, converged = int(result.nit), bool(result.success)
            label = f"L-BFGS-B with the exact gradient ({mode}-mode JAX)"
    except _OutOfTime:
        iterations, label = tracker.count, f"{method} (stopped at the wall-time limit)"
    z_best = tracker.best_z if tracker.best_z is not None else z0
    fitted = _unpack(np.asarray(z_best * scale), paths, shapes)
    as_value = lambda a: float(a) if np.ndim(a) == 0 else np.asarray(a).tolist()  # noqa: E731
    to_np = lambda d: {k: np.asarray(v) for k, v in (d or {}).items()}  # noqa: E731
    return FitOutcome(
        values={p: as_value(fitted[p]) for p in paths}, initial={p: as_value(initial[p]) for p in paths},
        loss_initial=float(tracker.first), loss_final=float(tracker.best), iterations=iterations,
        simulations=tracker.count, converged=converged, wall_time_s=time.perf_counter() - start,
        predictions_initial=to_np(tracker.first_preds), predictions_final=to_np(tracker.best_preds), method=label,
    )


class _OutOfTime(Exception):
    pass


class _Tracker:
    """Evaluates (loss, predictions, residuals) and the derivative once per point, counting simulations
    and keeping the best point; a failed simulation away from the start counts as a very large loss."""

    def __init__(self, evaluate, args: tuple, deadline: float,
                 on_evaluation: Callable[[int, float], None] | None = None):
        self.evaluate, self.args, self.deadline, self.on_evaluation = evaluate, args, deadline, on_evaluation
        self.count, self.best, self.best_z = 0, math.inf, None
        self.first = self.first_preds = self.best_preds = None
        self._last: tuple | None = None

    def _at(self, z) -> tuple:
        z = np.asarray(z, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], z):
            return self._last[1]
        if self.count and time.perf_counter() > self.deadline:
            raise _OutOfTime
        self.count += 1
        try:
            (value, preds, residuals), derivative = self.evaluate(jnp.asarray(z), *self.args)
            out = (float(value), preds, np.asarray(residuals), np.asarray(derivative, dtype=float))
        except (JaxonomyError, RuntimeError, ValueError) as exc:
            if self.first is None:
                raise ToolError(f"the model does not simulate at the starting values: {str(exc).splitlines()[0]}"
                                ) from None
            out = (math.inf, None, None, None)
        if not math.isfinite(out[0]) or not np.all(np.isfinite(out[3])):
            out = (math.inf, None, None, None)
        else:
            if self.first is None:
                self.first, self.first_preds = out[0], out[1]
            if out[0] < self.best:
                self.best, self.best_z, self.best_preds = out[0], z.copy(), out[1]
        self._last = (z.copy(), out)
        if self.on_evaluation is not None:
            self.on_evaluation(self.count, self.best)
        return out

    def value_and_grad(self, z):
        value, _, residuals, derivative = self._at(z)
        if derivative is None:
            return 1e30, np.zeros_like(z)
        grad = derivative if derivative.ndim == 1 else 2.0 * derivative.T @ residuals
        return value, grad

    def residuals(self, z):
        residuals = self._at(z)[2]
        if residuals is None:
            raise ToolError("the simulation failed at a trial point of the fit; give bounds that keep the "
                            "parameters where the model simulates")
        return residuals

    def jacobian(self, z):
        return self._at(z)[3]


def _unpack(theta, paths, shapes) -> dict:
    out, k = {}, 0
    for p in paths:
        n = int(np.prod(shapes[p], dtype=int))
        out[p] = theta[k:k + n].reshape(shapes[p])
        k += n
    return out


def _loss_function(diagram, ports, paths, shapes, signal_names, mode, options):
    """jit of `((loss, predictions, residuals), derivative)` at z = theta / scale, every value an argument.

    The residuals are r = (simulated - measured) / sqrt(N * signals) and the loss is sum(r**2), the mean
    over signals of each one's mean squared error. The derivative is the Jacobian of r (forward mode) or
    the gradient of the loss (reverse mode).
    """
    import jaxonomy as jx

    def residuals(z, scale, context, stop, t_data, measured):
        ctx = context.with_parameters(_unpack(z * scale, paths, shapes))
        res = jx.simulate(diagram, ctx, (0.0, stop), options, recorded_signals=ports)
        preds, parts = {}, []
        weight = 1.0 / jnp.sqrt(t_data.shape[0] * len(signal_names))
        for name, (base, index) in signal_names.items():
            y = res.outputs[base]
            y = y[(slice(None), *index)] if index else y
            if y.ndim != 1:
                raise ToolError(f"signal '{base}' is a vector ({y.shape[1:]} per sample); name one component in "
                                f"the data, e.g. '{base}[0]'")
            preds[name] = jnp.interp(t_data, res.time, y)
            parts.append((preds[name] - measured[name]) * weight)
        r = jnp.concatenate(parts)
        return r, (jnp.sum(r**2), preds, r)

    if mode == "reverse":
        def reverse(z, *args):
            def loss(zz):
                aux = residuals(zz, *args)[1]
                return aux[0], aux

            (_, aux), grad = jax.value_and_grad(loss, has_aux=True)(z)
            return aux, grad

        return jax.jit(reverse)

    def forward(z, *args):
        jac, aux = jax.jacfwd(lambda zz: residuals(zz, *args), has_aux=True)(z)
        return aux, jac

    return jax.jit(forward)


def _bounds(paths, shapes, bounds: dict, scale: np.ndarray) -> list[tuple[float | None, float | None]]:
    unknown = set(bounds) - set(paths)
    if unknown:
        raise ToolError(f"bounds for {sorted(unknown)}, which are not among the fitted parameters {paths}")
    box, k = [], 0
    for p in paths:
        n = int(np.prod(shapes[p], dtype=int))
        lo, hi = (list(bounds[p]) + [None, None])[:2] if p in bounds else (None, None)
        if lo is not None and hi is not None and lo > hi:
            raise ToolError(f"bounds for '{p}': lower {lo} is above upper {hi}; swap them")
        for j in range(n):
            s = scale[k + j]
            box.append((None if lo is None else lo / s, None if hi is None else hi / s))
        k += n
    return box
