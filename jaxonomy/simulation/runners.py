"""Runners built on `simulate`: stepping a simulation, solver settings, derivatives.

- `Simulator(system).advance_to(tf, context)` continues a run from
  `context.time` in segments (co-simulation, interactive stepping);
- `ODESolverOptions` / `ODESolver`: solver settings with their own defaults,
  turned into `SimulatorOptions`;
- `simulate_jacfwd`: forward-mode Jacobian of a run's result w.r.t. parameters;
- `scalar_cost_simulate`: a scalar cost of a run and its reverse-mode gradient;
- `estimate_max_major_steps`: a budget of major steps for a time span.

Everything here calls the public `simulate`; nothing reaches into the loop.
Batch runners over many diagrams or devices live in `sweeps.py`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from ..framework.errors import OptionsError, SimulationError
from ..framework.plan import get_plan
from .options import SOLVER_ALIASES, SimulatorOptions, resolve_solver_name
from .options import ODE_SOLVER_DEFAULT_ATOL, ODE_SOLVER_DEFAULT_RTOL
from .results import SimulationResults
from .simulator import simulate, simulate_segment

__all__ = [
    "estimate_max_major_steps",
    "ODESolverOptions",
    "ODESolver",
    "Simulator",
    "SimulatorState",
    "JacobianResult",
    "simulate_jacfwd",
    "scalar_cost_simulate",
]

# A run that ends this close to tf (relative) has reached it; anything earlier was stopped by an event.
_REACHED_RTOL = 1e-12


# -- step budget --------------------------------------------------------------------


def _span(tspan, who: str) -> tuple[float, float]:
    if tspan is None or len(tspan) != 2:
        raise OptionsError(f"{who} needs tspan=(t0, tf), got {tspan!r}")
    t0, tf = float(tspan[0]), float(tspan[1])
    if not tf >= t0:
        raise OptionsError(f"{who}: tspan=({t0:g}, {tf:g}) ends before it starts; give tf >= t0")
    return t0, tf


def estimate_max_major_steps(system, tspan, max_major_step_length: float | None = None,
                             safety_factor: int = 2) -> int:
    """A budget for `SimulatorOptions(max_major_steps=...)` over `tspan = (t0, tf)`.

    The shortest interval between major steps is the smallest finite period of
    the system's periodic updates (read from its evaluation plan), or
    `max_major_step_length` if that is smaller. The estimate is
    `max(100, safety_factor * whole_periods)`, where `whole_periods` is the
    number of whole `min_period`s in `tf - t0`, counted without floating-point
    loss (`10.0 // 0.01` is 999; here it counts 1000), and 200 when the system
    has neither (a purely continuous model needs major steps only for its
    events). For t0 = 0 this is the `tf // min_period` rule.
    Zero-crossing events are not counted: a model with many events needs more.

    Raises `OptionsError` for a malformed `tspan`, a non-positive
    `max_major_step_length` or a `safety_factor` below 1.

    ```python
    n = estimate_max_major_steps(diagram, (0.0, 10.0))  # 10 Hz controller: 200
    ```
    """
    t0, tf = _span(tspan, "estimate_max_major_steps")
    if not safety_factor >= 1:
        raise OptionsError(f"estimate_max_major_steps: safety_factor must be at least 1, got {safety_factor}")
    if max_major_step_length is not None and not max_major_step_length > 0:
        raise OptionsError(
            f"estimate_max_major_steps: max_major_step_length must be positive, got {max_major_step_length}"
        )
    periods = [float(e.update.period) for e in get_plan(system).periodic
               if math.isfinite(float(e.update.period)) and float(e.update.period) > 0]
    if max_major_step_length is not None:
        periods.append(float(max_major_step_length))
    if not periods:
        return 200
    ratio = (tf - t0) / min(periods)
    # Whole periods in the span, robust to rounding: 10.0 // 0.01 is 999 in floating point.
    whole = math.floor(ratio + 1e-9 * max(1.0, ratio))
    return max(100, int(safety_factor * whole))


# -- solver settings ----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ODESolverOptions:
    """Settings of the ODE solver alone, with looser defaults than `SimulatorOptions`.

    - `method`: a name `SimulatorOptions(ode_solver_method=...)` accepts
      ("dopri5"/"rk45"/"non-stiff", "tsit5", "bdf"/"stiff", "rk4", "auto"), any case;
    - `rtol`, `atol`: error tolerances (defaults 1e-3 and 1e-6, where
      `SimulatorOptions` uses 1e-6 and 1e-8);
    - `min_step_size`, `max_step_size`: bounds on the minor step (None: none);
      for "rk4" `max_step_size` is the fixed step (0.01 when unset).

    Raises `OptionsError` for an unknown method or non-positive values.
    """

    method: str = "dopri5"
    rtol: float = ODE_SOLVER_DEFAULT_RTOL
    atol: float = ODE_SOLVER_DEFAULT_ATOL
    min_step_size: float | None = None
    max_step_size: float | None = None

    def __post_init__(self) -> None:
        if str(self.method).lower() not in SOLVER_ALIASES:
            raise OptionsError(f"ODESolverOptions: method={self.method!r} is not known; "
                               f"use one of {sorted(SOLVER_ALIASES)}")
        for name in ("rtol", "atol"):
            if not getattr(self, name) > 0:
                raise OptionsError(f"ODESolverOptions: {name} must be positive, got {getattr(self, name)}")
        for name in ("min_step_size", "max_step_size"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise OptionsError(f"ODESolverOptions: {name} must be positive, got {value}")
        if self.min_step_size and self.max_step_size and self.min_step_size > self.max_step_size:
            raise OptionsError(f"ODESolverOptions: min_step_size={self.min_step_size} is larger than "
                               f"max_step_size={self.max_step_size}")

    def simulator_fields(self) -> dict:
        """The `SimulatorOptions` fields these settings set."""
        return {"ode_solver_method": self.method, "rtol": self.rtol, "atol": self.atol,
                "min_minor_step_size": self.min_step_size, "max_minor_step_size": self.max_step_size}


class ODESolver:
    """The ODE solver settings for one system: a thin wrapper over `simulate`.

    There is no separate integrator: `integrate` calls `simulate` with these
    settings, so the system's periodic updates and zero-crossing events still
    act during the interval (a purely continuous system is integrated as a
    plain ODE). `method_name` is the solver that runs ("dopri5", "tsit5",
    "bdf" or "rk4"; "auto" picks bdf for a system with a mass matrix).

    ```python
    solver = ODESolver(system, ODESolverOptions(method="bdf", rtol=1e-8, atol=1e-10))
    results = solver.integrate(system.create_context(), (0.0, 1.0))
    sim = Simulator(system, ode_solver=solver)
    ```
    """

    def __init__(self, system, options: ODESolverOptions | None = None):
        self.system = system
        self.options = options if options is not None else ODESolverOptions()
        if not isinstance(self.options, ODESolverOptions):
            raise OptionsError(f"ODESolver: options must be ODESolverOptions, got {type(self.options).__name__}")

    @property
    def method(self) -> str:
        """The method as given (an alias such as "rk45" stays as it is)."""
        return self.options.method

    @property
    def method_name(self) -> str:
        """The solver that runs: "dopri5", "tsit5", "bdf" or "rk4"."""
        has_mass = any(leaf.has_mass_matrix for leaf in get_plan(self.system).leaves)
        return resolve_solver_name(self.options.method, has_mass)

    def to_simulator_options(self, base: SimulatorOptions | None = None) -> SimulatorOptions:
        """`base` (default `SimulatorOptions()`) with this solver's method, tolerances and step bounds."""
        return (base or SimulatorOptions()).replace(**self.options.simulator_fields())

    def integrate(self, context, t_span, recorded_signals: dict | None = None,
                  base_options: SimulatorOptions | None = None) -> SimulationResults:
        """`simulate(self.system, context, t_span, ...)` with this solver's settings."""
        return simulate(self.system, context, t_span, options=self.to_simulator_options(base_options),
                        recorded_signals=recorded_signals)

    def __repr__(self) -> str:
        return f"ODESolver({self.system.name!r}, {self.options!r})"


# -- stepping -----------------------------------------------------------------------


class SimulatorState(NamedTuple):
    """Where `Simulator.advance_to` stopped.

    - `context`: the context at the reached time (`context.time` set);
    - `results_data`: the segment's `SimulationResults` (its `time` and
      `outputs`) when the `Simulator` records signals, else None;
    - `step_end_reason`: "reached_tf", or "terminal_event" when a terminal
      zero-crossing ended the segment early (`context.time < tf`); None when the
      context is traced (inside `jit`), where the time is not known on the host.
    """

    context: Any
    results_data: SimulationResults | None
    step_end_reason: str | None


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


class Simulator:
    """Runs `system` in segments: each `advance_to(tf, context)` continues from `context.time`.

    - `ode_solver`: an `ODESolver`, a method name (as `ode_solver_method`), or
      None (the method in `options`). An `ODESolver`'s tolerances and step
      bounds replace those in `options`;
    - `options`: `SimulatorOptions` for every segment (default `SimulatorOptions()`).
      The step budget is not estimated (use `estimate_max_major_steps`);
      `return_context` is always on;
    - `recorded_signals`: `{name: port}` recorded in each segment's `results_data`;
    - `start_time`: the t0 of the equivalent single run. Periodic updates declared
      relative to the start (the default, `absolute_time=False`) tick at
      `start_time + offset + k * period` in every segment, and an update that
      fires once at the start (an infinite period) fires in the first segment only.

    Segments may end anywhere. They give the same final state as one `simulate`
    over the whole span, up to the solver tolerance (each segment restarts the
    step-size control).

    ```python
    sim = Simulator(diagram, ode_solver="dopri5", options=SimulatorOptions(rtol=1e-8))
    state = sim.advance_to(1.0, diagram.create_context())
    state = sim.advance_to(2.0, state.context)
    ```
    """

    def __init__(self, system, ode_solver: ODESolver | str | None = None, options: SimulatorOptions | None = None,
                 *, recorded_signals: dict | None = None, start_time: float = 0.0):
        if options is not None and not isinstance(options, SimulatorOptions):
            raise OptionsError(f"Simulator: options must be SimulatorOptions, got {type(options).__name__}")
        options = options or SimulatorOptions()
        if isinstance(ode_solver, ODESolver):
            options = ode_solver.to_simulator_options(options)
        elif isinstance(ode_solver, str):
            options = options.replace(ode_solver_method=ode_solver)
        elif ode_solver is not None:
            raise OptionsError(
                f"Simulator: ode_solver must be an ODESolver or a method name, got {type(ode_solver).__name__}"
            )
        self.system = system
        # The next segment starts from the returned context, so it is always returned.
        self.options = options if options.return_context else options.replace(return_context=True)
        self.recorded_signals = dict(recorded_signals) if recorded_signals else None
        self.start_time = float(start_time)

    def advance_to(self, tf: float, context) -> SimulatorState:
        """Simulate from `context.time` to `tf` and return the `SimulatorState` there.

        Raises `SimulationError` when `tf` is before `context.time`, and whatever
        `simulate` raises.
        """
        t_start = context.time
        if _is_concrete(t_start) and _is_concrete(tf):
            t_start, tf_value = float(t_start), float(tf)
            if tf_value < t_start:
                raise SimulationError(f"Simulator.advance_to: tf={tf_value:g} is before the context's time "
                                      f"{t_start:g}; advance to a later time")
            if tf_value == t_start:
                return SimulatorState(context, None, "reached_tf")
        results = simulate_segment(self.system, context, (t_start, tf), self.start_time, options=self.options,
                                   recorded_signals=self.recorded_signals)
        final = results.context
        reason = None
        if final is not None and _is_concrete(final.time) and _is_concrete(tf):
            reached = float(final.time) >= float(tf) - _REACHED_RTOL * max(1.0, abs(float(tf)))
            reason = "reached_tf" if reached else "terminal_event"
        return SimulatorState(final, results if self.recorded_signals else None, reason)


# -- derivatives --------------------------------------------------------------------


class JacobianResult(NamedTuple):
    """What `simulate_jacfwd(..., return_value=True)` returns: the output and its Jacobian w.r.t. the parameters.

    `jacobian` has the structure of `params` at its leaves, each leaf of shape
    `value.shape + leaf.shape` (for a pytree output, one such tree per output leaf,
    as `jax.jacfwd` gives).
    """

    value: Any
    jacobian: Any


def final_continuous_state(results: SimulationResults) -> jax.Array:
    """The final continuous state of a run as one flat vector (leaves in plan order)."""
    if results.context is None:
        raise OptionsError("the run returned no context (return_context=False); keep return_context=True")
    flat, _ = ravel_pytree(results.context.continuous_state)
    return flat


def _sum_of_squares(results: SimulationResults) -> jax.Array:
    x = final_continuous_state(results)
    return jnp.sum(x * x)


def simulate_jacfwd(system, context_fn: Callable[[Any], Any], t_span, params,
                    output_fn: Callable[[Any], Any] | None = None, *,
                    options: SimulatorOptions | None = None,
                    recorded_signals: dict | None = None, output_from: str = "context",
                    return_value: bool = False):
    """Forward-mode Jacobian of a run's output with respect to `params`.

    `context_fn(params) -> context` builds the initial context (parameters,
    initial state) from `params`, any pytree of arrays. Runs `jax.jacfwd`
    through `simulate` with `options` (default `SimulatorOptions()`) set to
    `diff_mode="forward"`.

    `output_fn` picks the output. With `output_from="context"` (the default, as
    Jaxonomy 3.1) it receives the final context; the default output is
    `ctx.continuous_state` (for a diagram, the list of the leaves' states).
    With `output_from="results"` it receives the `SimulationResults`; the
    default output is the final continuous state as one flat vector
    (`final_continuous_state`), and `recorded_signals` are passed on for an
    `output_fn` that reads `results.outputs` (fixed-size buffers, padded with
    the last sample).

    Returns the Jacobian, with the structure of `params` at its leaves, each
    leaf of shape `value.shape + leaf.shape` (for a pytree output, one such
    tree per output leaf, as `jax.jacfwd` gives). With `return_value=True` it
    returns `JacobianResult(value, jacobian)`: the output and the Jacobian from
    the same run.

    ```python
    def context_fn(p):
        return diagram.create_context().with_parameters({"k.gain": p["k"]})
    jac = simulate_jacfwd(diagram, context_fn, (0.0, 1.0), {"k": 0.5})
    value, jac = simulate_jacfwd(diagram, context_fn, (0.0, 1.0), {"k": 0.5}, return_value=True)
    ```
    """
    if output_from not in ("context", "results"):
        raise OptionsError(f"simulate_jacfwd: output_from={output_from!r} is not 'context' (output_fn(final "
                           "context)) or 'results' (output_fn(SimulationResults))")
    if output_from == "context" and recorded_signals is not None:
        raise OptionsError("simulate_jacfwd: recorded_signals need output_from='results' (an output_fn of the "
                           "final context cannot read them)")
    opts = (options or SimulatorOptions()).replace(diff_mode="forward", enable_autodiff=False)
    if output_from == "context":
        if not opts.return_context:
            raise OptionsError("simulate_jacfwd: output_from='context' needs the final context; keep "
                               "SimulatorOptions(return_context=True)")
        pick = output_fn or (lambda ctx: ctx.continuous_state)

        def output_of(results):
            return pick(results.context)
    else:
        output_of = output_fn or final_continuous_state

    def run(p):
        out = output_of(simulate(system, context_fn(p), t_span, options=opts, recorded_signals=recorded_signals))
        return out, out

    jacobian, value = jax.jacfwd(run, has_aux=True)(params)
    return JacobianResult(value, jacobian) if return_value else jacobian


def scalar_cost_simulate(system, context_fn: Callable[[Any], Any], t_span, params,
                         cost_fn: Callable[[SimulationResults], Any] | None = None, *,
                         options: SimulatorOptions | None = None, return_grad: bool = False):
    """A scalar cost of one run, and its reverse-mode gradient w.r.t. `params`.

    `context_fn(params) -> context` as in `simulate_jacfwd`. `cost_fn(results)`
    returns a scalar; the default is the sum of squares of the final continuous
    state. Runs `simulate` with `options` (default `SimulatorOptions()`) set to
    reverse mode (`enable_autodiff=True`), so no signals are recorded: a cost
    over time is accumulated inside the diagram. Feed the running cost into an
    `Integrator` (or use `IntegratedQuadraticCost`) and read its final state:

    ```python
    # builder.connect(running_cost.output_ports[0], acc.input_ports[0]), acc = Integrator(0.0)
    def cost_fn(results):
        return results.context[acc.system_id].continuous_state
    cost, grad = scalar_cost_simulate(diagram, context_fn, (0.0, 5.0), params, cost_fn, return_grad=True)
    ```

    Returns the cost (a scalar array), or `(cost, grad)` with `return_grad=True`,
    `grad` shaped like `params` (from `jax.value_and_grad`). Raises
    `OptionsError` when the cost is not a scalar.
    """
    opts = (options or SimulatorOptions()).replace(enable_autodiff=True, diff_mode="reverse")
    cost_fn = cost_fn or _sum_of_squares

    def cost(p):
        value = jnp.asarray(cost_fn(simulate(system, context_fn(p), t_span, options=opts)))
        if value.shape != ():
            raise OptionsError(f"scalar_cost_simulate: cost_fn must return a scalar, got shape {value.shape}; "
                               "reduce it, e.g. with jnp.sum")
        return value

    if return_grad:
        return jax.value_and_grad(cost)(params)
    return cost(params)
