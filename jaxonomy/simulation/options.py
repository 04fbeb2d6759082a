"""`SimulatorOptions`: a small, validated set of knobs.

Unknown names and conflicting combinations raise `OptionsError` instead of
being ignored.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

import numpy as np

from ..framework.errors import OptionsError
from .solvers import SOLVER_ALIASES  # derived from the solver registry, the one list of solvers

__all__ = ["SimulatorOptions", "SOLVER_ALIASES", "resolve_solver_name", "DEFAULT_RTOL", "DEFAULT_ATOL",
           "ODE_SOLVER_DEFAULT_RTOL", "ODE_SOLVER_DEFAULT_ATOL"]

# The error tolerances' defaults, read by SimulatorOptions, ODESolverOptions (runners.py) and the
# model spec. ODESolverOptions keeps Jaxonomy 3.1's looser defaults for the solver settings alone.
DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-8
ODE_SOLVER_DEFAULT_RTOL = 1e-3
ODE_SOLVER_DEFAULT_ATOL = 1e-6


def resolve_solver_name(method: str, has_mass_matrix: bool) -> str:
    key = str(method).lower()
    if key not in SOLVER_ALIASES:
        raise OptionsError(
            f"ode_solver_method={method!r} is not known; use one of {sorted(SOLVER_ALIASES)}"
        )
    name = SOLVER_ALIASES[key]
    if name == "auto":
        return "bdf" if has_mass_matrix else "dopri5"
    if has_mass_matrix and name != "bdf":
        raise OptionsError(
            f"ode_solver_method={method!r} cannot integrate a model with a mass matrix (a DAE); use 'bdf' or 'auto'"
        )
    return name


@dataclasses.dataclass(frozen=True, init=False)
class SimulatorOptions:
    """Options of `simulate`.

    - `math_backend`: only "jax".
    - `enable_autodiff` / `diff_mode`: "reverse" builds a checkpointed loop that
      `jax.grad` can differentiate; "forward" a loop for `jax.jvp`/`jacfwd`.
    - `max_major_steps`: budget of major steps (discrete updates, events and
      intervals); `max_steps`: budget of solver steps. Running out raises.
    - `buffer_length`: recording rows per chunk (default 1024; host runs grow
      without limit, chunk by chunk; under `jax.jit` it is the fixed size
      (default 2048), and overflow raises).
    - `ode_solver_method`, `rtol`, `atol`, `min_minor_step_size`,
      `max_minor_step_size`, `max_major_step_length`.
    - `zc_bisection_loop_count`: the event search's budget of bisections. The
      search (regula falsi with the Anderson-Bjorck correction, bisecting when two
      iterations fail to halve the bracket) ends when the crossing is bracketed to
      a few ulps of time, or after this many bisections: a guard that jumps is
      then located to the probe interval / 2**count at worst.
    - `max_checkpoints`: steps per level of the reverse-mode loop's nested
      checkpointing (default 16): it keeps about max_checkpoints * log(max_steps,
      max_checkpoints) carries, and recomputes each step about log(...) times.
      Smaller values nest deeper and compile longer (2: about 3x the compile
      time of 16 on a small model).
    - `wall_time_limit`: seconds; a host run checks it between chunks and raises
      `SimulationError` when exceeded (for servers that must stay responsive).
    - `enable_tracing`: False runs the same program without compiling it
      (`jax.disable_jit`): every operation runs eagerly, so breakpoints and prints
      in block callbacks see concrete values. Slow; results are the same.
    - `save_time_series`: as in Jaxonomy 3.1, recording follows `recorded_signals`
      (this flag reads True when signals are recorded); True without
      `recorded_signals` raises `OptionsError` in `simulate`.
    - `int_time_scale`: "auto" or a positive number of seconds. Accepted for
      Jaxonomy 3.1 code and validated; it changes nothing, because periodic
      events sit on an exact rational time base (`schedule.py`) at any horizon,
      finer than any integer scale (docs/compat.md).
    - `record_event_times`: True logs when each zero-crossing event fires:
      `results.event_times` is `{k: times}` with one key per event of
      `diagram.zero_crossing_events.events` (its index k). The log holds
      `max_event_times` entries for all events together (default 64); events
      past that are counted (`results.event_times.dropped`, host runs) and
      warned about, not logged. Under `jax.jit`/`vmap` each value has shape
      (max_event_times,), NaN after the event's times. None when off (the
      default: the loop then carries no log) or without zero-crossing events.
      Up to 64 entries the loop stays on XLA's fast path; a longer log costs
      2-4x on a small model (`jaxonomy/simulation/event_log.py`).
    """

    math_backend: str = "jax"
    enable_tracing: bool = True
    enable_autodiff: bool = False
    diff_mode: str | None = None
    max_checkpoints: int | None = None
    max_major_steps: int | None = None
    max_major_step_length: float | None = None
    max_steps: int | None = None
    buffer_length: int | None = None
    ode_solver_method: str = "auto"
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    min_minor_step_size: float | None = None
    max_minor_step_size: float | None = None
    zc_bisection_loop_count: int = 40
    zeno_event_limit: int = 100
    wall_time_limit: float | None = None
    return_context: bool = True
    save_time_series: bool = False
    int_time_scale: Any = "auto"
    record_event_times: bool = False
    max_event_times: int = 64

    def __init__(self, **kwargs: Any):
        names = [f.name for f in dataclasses.fields(self)]
        aliases = {"max_major_step_size": "max_major_step_length"}
        for key in list(kwargs):
            if key in aliases:
                kwargs[aliases[key]] = kwargs.pop(key)
        for key in kwargs:
            if key not in names:
                close = difflib.get_close_matches(key, names, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise OptionsError(f"SimulatorOptions has no option '{key}'{hint}")
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, kwargs.get(field.name, field.default))
        self._validate()
        # Options key the compile cache; hash them once, not on every simulate.
        object.__setattr__(self, "_hash", hash(tuple(getattr(self, f.name) for f in dataclasses.fields(self))))

    def __hash__(self) -> int:
        return self._hash

    def _validate(self) -> None:
        if self.math_backend != "jax":
            raise OptionsError(
                f"math_backend={self.math_backend!r} is not available; 'jax' is the only backend (for a run "
                "without compilation pass enable_tracing=False)"
            )
        if self.int_time_scale not in ("auto", None) and not (
                isinstance(self.int_time_scale, (int, float)) and 0 < self.int_time_scale < float("inf")):
            raise OptionsError(f"int_time_scale={self.int_time_scale!r} must be 'auto' or a positive number of seconds")
        for name in ("save_time_series", "enable_tracing", "record_event_times"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise OptionsError(f"{name} must be True or False, got {getattr(self, name)!r}")
        modes = {None, "auto", "reverse", "forward", "none"}
        if self.diff_mode not in modes:
            raise OptionsError(f"diff_mode={self.diff_mode!r} must be one of {sorted(m for m in modes if m)}")
        if self.diff_mode == "none" and self.enable_autodiff:
            raise OptionsError("diff_mode='none' conflicts with enable_autodiff=True; drop one of them")
        if self.diff_mode == "forward" and self.enable_autodiff:
            raise OptionsError(
                "diff_mode='forward' conflicts with enable_autodiff=True (reverse mode); drop one of them"
            )
        for name in ("rtol", "atol"):
            if not getattr(self, name) > 0:
                raise OptionsError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("max_major_steps", "max_steps", "buffer_length", "max_checkpoints", "max_event_times"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value < 1):
                raise OptionsError(f"{name} must be a positive integer, got {value}")
        for name in ("min_minor_step_size", "max_minor_step_size", "max_major_step_length", "wall_time_limit"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise OptionsError(f"{name} must be positive, got {value}")
        if (self.min_minor_step_size and self.max_minor_step_size
                and self.min_minor_step_size > self.max_minor_step_size):
            raise OptionsError("min_minor_step_size is larger than max_minor_step_size")
        if self.max_checkpoints is not None and self.max_checkpoints < 2:
            raise OptionsError(f"max_checkpoints must be at least 2, got {self.max_checkpoints}")
        if not 1 <= self.zc_bisection_loop_count <= 200:
            raise OptionsError("zc_bisection_loop_count must be between 1 and 200")
        resolve_solver_name(self.ode_solver_method, False)

    @property
    def reverse_mode(self) -> bool:
        return bool(self.enable_autodiff) or self.diff_mode == "reverse"

    def replace(self, **changes: Any) -> "SimulatorOptions":
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values.update(changes)
        return SimulatorOptions(**values)
