"""Static nonlinearities (saturation, dead zones, quantisation), rate limiters, backlash and `Stop`.

Hard nonlinearities declare a zero crossing at each kink or jump, so the
solver stops there instead of stepping across; the events have no reset map.
For a scalar input the guard is the smooth distance to the breakpoint (its
crossing time is located to bisection precision); for an array input it is
the parity of the number of elements past the breakpoint, which flips each
time one element crosses.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import block_error as _error
from .base import float_parameter, floating
from .discrete import check_period, held

__all__ = [
    "Saturate",
    "SoftSaturate",
    "DeadZone",
    "DeadZoneInverse",
    "Quantizer",
    "RateLimiter",
    "SoftRateLimiter",
    "Backlash",
    "Stop",
    "soft_saturate",
    "soft_dead_zone",
]

_MODE_DOC = ParamDoc("'hard' for the exact nonlinearity, 'soft' for a smooth approximation.", choices=("hard", "soft"))
_SHARPNESS_DOC = ParamDoc("Sharpness of the soft version (larger is closer to the hard one).", unit="1/unit of u")


def soft_saturate(x, lower_limit=-jnp.inf, upper_limit=jnp.inf, sharpness=10.0):
    """A smooth clip of `x` to [lower_limit, upper_limit].

    `x - softplus(s (x - upper)) / s + softplus(s (lower - x)) / s`: within
    about 1/s of a limit it bends smoothly; it tends to `jnp.clip` as the
    sharpness `s` grows and stays finite with infinite limits.
    """
    x = floating(x)
    s = sharpness
    return x - jax.nn.softplus(s * (x - upper_limit)) / s + jax.nn.softplus(s * (lower_limit - x)) / s


def soft_dead_zone(x, half_range=1.0, sharpness=10.0):
    """A smooth dead zone: about 0 on [-half_range, half_range] and x -/+ half_range outside
    (the smooth counterpart of the shifted dead zone, `x - soft_saturate(x, -h, h)`)."""
    return floating(x) - soft_saturate(x, -half_range, half_range, sharpness)


def _check_choice(block: LeafSystem, name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise _error(block, f"{name}={value!r} is not one of {list(choices)}")


def _crossing_guard(distance):
    """Scalar guard that changes sign when (an element of) `distance` changes sign."""
    distance = jnp.asarray(distance, float)
    if distance.ndim == 0:
        return distance
    return jnp.mod(jnp.sum(distance > 0), 2).astype(float) - 0.5


def _level_guard(level):
    """Scalar guard that changes whenever the integer `level` (or an element of it) changes."""
    level = jnp.asarray(level, float)
    if level.ndim == 0:
        return level
    return jnp.sum(level.ravel() * (1.0 + jnp.arange(level.size) * np.pi))


@block_info(
    category="nonlinear",
    summary="Clips its input to [lower_limit, upper_limit].",
    description=(
        "y = clip(u, lower_limit, upper_limit). Limits are parameters, or inputs with "
        "enable_dynamic_*_limit; a missing limit is infinite. limit=L is shorthand for lower_limit=-L, "
        "upper_limit=L. mode 'soft' uses soft_saturate with the given sharpness. In hard mode each limit "
        "is a zero crossing, so the times where u crosses a limit are located."
    ),
    parameters={
        "upper_limit": "Upper limit (None: none).",
        "enable_dynamic_upper_limit": "Read the upper limit from the input 'upper_limit'.",
        "lower_limit": "Lower limit (None: none).",
        "enable_dynamic_lower_limit": "Read the lower limit from the input 'lower_limit'.",
        "mode": _MODE_DOC,
        "sharpness": _SHARPNESS_DOC,
        "limit": "Symmetric shorthand: lower_limit=-limit, upper_limit=limit (keyword only).",
    },
    inputs=[PortDoc("in_0", "Signal u."), PortDoc("upper_limit", "Upper limit (with enable_dynamic_upper_limit)."),
            PortDoc("lower_limit", "Lower limit (with enable_dynamic_lower_limit).")],
    outputs=[PortDoc("out_0", "Saturated signal.", shape="shape of u")],
    example="Saturate(upper_limit=1.0, lower_limit=-1.0)",
)
class Saturate(LeafSystem):
    def __init__(self, upper_limit=None, enable_dynamic_upper_limit=False, lower_limit=None,
                 enable_dynamic_lower_limit=False, mode="hard", sharpness=10.0, *, limit=None, **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "mode", mode, ("hard", "soft"))
        if limit is not None:
            if upper_limit is not None or lower_limit is not None:
                raise _error(self, f"limit={limit!r} is shorthand for both limits; do not also give "
                                   f"upper_limit={upper_limit!r} or lower_limit={lower_limit!r}")
            if np.any(np.asarray(resolve(limit)) < 0):
                raise _error(self, f"limit={limit!r} must not be negative (the limits are -limit and +limit)")
            upper_limit, lower_limit = resolve(limit), -float_parameter(limit)
        upper = np.inf if upper_limit is None else float_parameter(upper_limit)
        lower = -np.inf if lower_limit is None else float_parameter(lower_limit)
        if np.any(lower > upper):
            raise _error(self, f"lower_limit={_show(lower_limit)} is above upper_limit={_show(upper_limit)}; "
                               "swap them")
        self._mode = mode
        self._port = {"u": self.declare_input_port()}
        if enable_dynamic_upper_limit:
            self._port["upper"] = self.declare_input_port("upper_limit")
        else:
            self.declare_dynamic_parameter("upper_limit", upper)
        if enable_dynamic_lower_limit:
            self._port["lower"] = self.declare_input_port("lower_limit")
        else:
            self.declare_dynamic_parameter("lower_limit", lower)
        self.declare_dynamic_parameter("sharpness", float(resolve(sharpness)))
        self.declare_static_parameters(mode=mode, enable_dynamic_upper_limit=bool(enable_dynamic_upper_limit),
                                       enable_dynamic_lower_limit=bool(enable_dynamic_lower_limit))
        self.declare_output_port(self._output, requires_inputs=True)
        if mode == "hard":
            if enable_dynamic_upper_limit or upper_limit is not None:
                self.declare_zero_crossing(lambda t, s, *u, **p: _crossing_guard(self._u(u) - self._limits(u, p)[1]),
                                           name="upper_limit")
            if enable_dynamic_lower_limit or lower_limit is not None:
                self.declare_zero_crossing(lambda t, s, *u, **p: _crossing_guard(self._u(u) - self._limits(u, p)[0]),
                                           name="lower_limit")

    def _u(self, inputs):
        return floating(inputs[self._port["u"]])

    def _limits(self, inputs, params):
        upper = inputs[self._port["upper"]] if "upper" in self._port else params["upper_limit"]
        lower = inputs[self._port["lower"]] if "lower" in self._port else params["lower_limit"]
        return lower, upper

    def _output(self, time, state, *inputs, **params):
        lower, upper = self._limits(inputs, params)
        u = self._u(inputs)
        if self._mode == "soft":
            return soft_saturate(u, lower, upper, params["sharpness"])
        return jnp.clip(u, lower, upper)


def _show(value) -> str:
    value = resolve(value)
    return repr(float(value)) if np.ndim(value) == 0 and value is not None else repr(value)


@block_info(
    category="nonlinear",
    summary="Smooth saturation between lower_limit and upper_limit.",
    description="y = soft_saturate(u, lower_limit, upper_limit, sharpness): differentiable everywhere, "
                "tends to a hard clip as sharpness grows.",
    parameters={"lower_limit": "Lower limit.", "upper_limit": "Upper limit.", "sharpness": _SHARPNESS_DOC},
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Smoothly saturated signal.", shape="shape of u")],
    example="SoftSaturate(lower_limit=-1.0, upper_limit=1.0, sharpness=20.0)",
)
class SoftSaturate(LeafSystem):
    def __init__(self, lower_limit=0.0, upper_limit=1.0, sharpness=10.0, **kwargs):
        super().__init__(**kwargs)
        if np.any(np.asarray(resolve(lower_limit)) > np.asarray(resolve(upper_limit))):
            raise _error(self, f"lower_limit={_show(lower_limit)} is above upper_limit={_show(upper_limit)}; "
                               "swap them")
        if not float(resolve(sharpness)) > 0:
            raise _error(self, f"sharpness={sharpness!r} must be positive")
        self.declare_dynamic_parameter("lower_limit", lower_limit)
        self.declare_dynamic_parameter("upper_limit", upper_limit)
        self.declare_dynamic_parameter("sharpness", float(resolve(sharpness)))
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, lower_limit, upper_limit, sharpness:
                                 soft_saturate(u, lower_limit, upper_limit, sharpness), requires_inputs=True)


@block_info(
    category="nonlinear",
    summary="Zero output for inputs within +-half_range.",
    description=(
        "Hard mode: y = 0 where |u| <= half_range, else u (or u - sign(u) half_range with output_shifted, "
        "which makes the output continuous). Soft mode: a smooth version (soft_dead_zone when shifted; "
        "u times a smooth step of |u| - half_range otherwise). The hard edges at +-half_range are zero "
        "crossings."
    ),
    parameters={
        "half_range": "Half width of the dead band (>= 0).",
        "mode": _MODE_DOC,
        "sharpness": _SHARPNESS_DOC,
        "output_shifted": "Subtract half_range outside the band, so the output is continuous.",
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Signal with the dead band removed.", shape="shape of u")],
    example="DeadZone(half_range=0.5)",
)
class DeadZone(LeafSystem):
    def __init__(self, half_range=1.0, mode="hard", sharpness=10.0, output_shifted=False, **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "mode", mode, ("hard", "soft"))
        if np.any(np.asarray(resolve(half_range)) < 0):
            raise _error(self, f"half_range={half_range!r} must not be negative")
        self.declare_dynamic_parameter("half_range", half_range)
        self.declare_dynamic_parameter("sharpness", float(resolve(sharpness)))
        self.declare_static_parameters(mode=mode, output_shifted=bool(output_shifted))
        self._mode, self._shifted = mode, bool(output_shifted)
        self.declare_input_port()
        self.declare_output_port(self._output, requires_inputs=True)
        if mode == "hard":
            self.declare_zero_crossing(lambda t, s, u, half_range, **p: _crossing_guard(u - half_range), name="upper")
            self.declare_zero_crossing(lambda t, s, u, half_range, **p: _crossing_guard(u + half_range), name="lower")

    def _output(self, time, state, u, half_range, sharpness):
        u = floating(u)
        if self._mode == "soft":
            if self._shifted:
                return soft_dead_zone(u, half_range, sharpness)
            return u * (jax.nn.sigmoid(sharpness * (u - half_range)) + jax.nn.sigmoid(-sharpness * (u + half_range)))
        inside = jnp.abs(u) <= half_range
        outside = u - jnp.sign(u) * half_range if self._shifted else u
        return jnp.where(inside, 0.0, outside)


@block_info(
    category="nonlinear",
    summary="Inverse of the shifted dead zone: adds +-half_range away from zero.",
    description="y = u + half_range for u > 0, u - half_range for u < 0, and 0 at u = 0; used to compensate "
                "a dead band. The jump at u = 0 is a zero crossing.",
    parameters={"half_range": "Half width of the dead band to compensate (>= 0)."},
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Compensated signal.", shape="shape of u")],
    example="DeadZoneInverse(half_range=0.5)",
)
class DeadZoneInverse(LeafSystem):
    def __init__(self, half_range=1.0, **kwargs):
        super().__init__(**kwargs)
        if np.any(np.asarray(resolve(half_range)) < 0):
            raise _error(self, f"half_range={half_range!r} must not be negative")
        self.declare_dynamic_parameter("half_range", half_range)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, half_range: floating(u) + jnp.sign(u) * half_range,
                                 requires_inputs=True)
        self.declare_zero_crossing(lambda t, s, u, **p: _crossing_guard(u), name="zero")


@block_info(
    category="nonlinear",
    summary="Rounds its input to a multiple of interval.",
    description="y = interval * q(u / interval) with q = round, floor, ceil or fix (towards zero). Each change "
                "of level is a zero crossing. Its derivative is zero almost everywhere.",
    parameters={
        "interval": "Quantisation step (> 0).",
        "mode": ParamDoc("Rounding rule.", choices=("round", "floor", "ceil", "fix")),
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Quantised signal.", shape="shape of u")],
    differentiable=False,
    example="Quantizer(interval=0.1)",
    example_args={"interval": 0.1},
)
class Quantizer(LeafSystem):
    _ROUNDING = {"round": jnp.round, "floor": jnp.floor, "ceil": jnp.ceil, "fix": jnp.trunc}

    def __init__(self, interval, mode="round", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "mode", mode, tuple(self._ROUNDING))
        if not np.all(np.asarray(resolve(interval), dtype=float) > 0):
            raise _error(self, f"interval={interval!r} must be positive")
        self.declare_dynamic_parameter("interval", interval)
        self.declare_static_parameter("mode", mode)
        rounding = self._ROUNDING[mode]
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, interval: interval * rounding(floating(u) / interval),
                                 requires_inputs=True)
        self.declare_zero_crossing(lambda t, s, u, interval: _level_guard(rounding(jnp.asarray(u, float) / interval)),
                                   direction="edge_detection", name="level")


class _RateLimiterState(NamedTuple):
    last_output: Any
    started: Any


@block_info(
    category="nonlinear",
    summary="Limits how fast its output may rise or fall (discrete).",
    description=(
        "Every dt: y[k] = y[k-1] + clip(u[k] - y[k-1], lower_limit dt, upper_limit dt), where upper_limit is "
        "the largest rising rate and lower_limit the largest falling rate (negative). The first sample passes "
        "through. mode 'soft' replaces the clip by soft_saturate. Rates may come from inputs."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "upper_limit": ParamDoc("Largest rising rate (>= 0).", unit="unit of u / s"),
        "enable_dynamic_upper_limit": "Read the rising rate from the input 'upper_limit'.",
        "lower_limit": ParamDoc("Largest falling rate (<= 0).", unit="unit of u / s"),
        "enable_dynamic_lower_limit": "Read the falling rate from the input 'lower_limit'.",
        "mode": _MODE_DOC,
        "sharpness": _SHARPNESS_DOC,
    },
    inputs=[PortDoc("in_0", "Signal u."), PortDoc("upper_limit", "Rising rate (with enable_dynamic_upper_limit)."),
            PortDoc("lower_limit", "Falling rate (with enable_dynamic_lower_limit).")],
    outputs=[PortDoc("out_0", "Rate-limited signal, held over each sample period.", shape="shape of u")],
    example="RateLimiter(dt=0.01, upper_limit=2.0, lower_limit=-1.0)",
    example_args={"dt": 0.01},
)
class RateLimiter(LeafSystem):
    def __init__(self, dt, upper_limit=np.inf, enable_dynamic_upper_limit=False, lower_limit=-np.inf,
                 enable_dynamic_lower_limit=False, mode="hard", sharpness=10.0, **kwargs):
        super().__init__(**kwargs)
        dt = check_period(self, "dt", dt)
        _check_choice(self, "mode", mode, ("hard", "soft"))
        if np.any(np.asarray(resolve(upper_limit), dtype=float) < 0):
            raise _error(self, f"upper_limit={upper_limit!r} is the largest rising rate and must be >= 0")
        if np.any(np.asarray(resolve(lower_limit), dtype=float) > 0):
            raise _error(self, f"lower_limit={lower_limit!r} is the largest falling rate and must be <= 0")
        self.declare_static_parameters(dt=dt, mode=mode)
        self._dt, self._mode = dt, mode
        self._port = {"u": self.declare_input_port()}
        if enable_dynamic_upper_limit:
            self._port["upper"] = self.declare_input_port("upper_limit")
        else:
            self.declare_dynamic_parameter("upper_limit", np.asarray(resolve(upper_limit), dtype=float))
        if enable_dynamic_lower_limit:
            self._port["lower"] = self.declare_input_port("lower_limit")
        else:
            self.declare_dynamic_parameter("lower_limit", np.asarray(resolve(lower_limit), dtype=float))
        self.declare_dynamic_parameter("sharpness", float(resolve(sharpness)))
        self.declare_discrete_state(default_value=lambda u, *rest: _RateLimiterState(jnp.zeros_like(u * 1.0),
                                                                                     jnp.asarray(False)))
        self.declare_periodic_update(lambda t, s, *u, **p: _RateLimiterState(self._next(s, u, p), jnp.asarray(True)),
                                     period=dt, offset=0.0)
        self.declare_output_port(lambda t, s, *u, **p: held(s, "last_output"), requires_inputs=False)

    def _next(self, state, inputs, params):
        u = jnp.asarray(inputs[self._port["u"]], float)
        upper = inputs[self._port["upper"]] if "upper" in self._port else params["upper_limit"]
        lower = inputs[self._port["lower"]] if "lower" in self._port else params["lower_limit"]
        last, started = state.discrete_state
        change = u - last
        if self._mode == "soft":
            change = soft_saturate(change, lower * self._dt, upper * self._dt, params["sharpness"])
        else:
            change = jnp.clip(change, lower * self._dt, upper * self._dt)
        return jnp.where(started, last + change, u)


@block_info(
    category="nonlinear",
    summary="Smooth rate limiter (RateLimiter with mode='soft').",
    description="As RateLimiter, with the change per sample passed through soft_saturate, so the output is "
                "differentiable in the input and the rates.",
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "upper_limit": ParamDoc("Largest rising rate (>= 0).", unit="unit of u / s"),
        "lower_limit": ParamDoc("Largest falling rate (<= 0).", unit="unit of u / s"),
        "sharpness": _SHARPNESS_DOC,
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Rate-limited signal, held over each sample period.", shape="shape of u")],
    example="SoftRateLimiter(dt=0.01, upper_limit=2.0, lower_limit=-2.0, sharpness=50.0)",
    example_args={"dt": 0.01},
)
class SoftRateLimiter(RateLimiter):
    def __init__(self, dt, upper_limit=np.inf, lower_limit=-np.inf, sharpness=10.0, **kwargs):
        super().__init__(dt, upper_limit=upper_limit, lower_limit=lower_limit, mode="soft", sharpness=sharpness,
                         **kwargs)


@block_info(
    category="nonlinear",
    summary="Mechanical play: the output follows the input only after it has taken up the slack.",
    description="Every dt: y[k] = clip(y[k-1], u[k] - width/2, u[k] + width/2); y[-1] = initial_output.",
    parameters={
        "width": "Total width of the play (>= 0).",
        "dt": ParamDoc("Sample period.", unit="s"),
        "initial_output": "Output before the first sample.",
    },
    inputs=[PortDoc("in_0", "Driving position u.")],
    outputs=[PortDoc("out_0", "Driven position, held over each sample period.", shape="shape of u")],
    example="Backlash(width=0.2, dt=0.01)",
)
class Backlash(LeafSystem):
    def __init__(self, width=1.0, dt=0.01, initial_output=0.0, **kwargs):
        super().__init__(**kwargs)
        dt = check_period(self, "dt", dt)
        if np.any(np.asarray(resolve(width), dtype=float) < 0):
            raise _error(self, f"width={width!r} must not be negative")
        self.declare_static_parameter("dt", dt)
        self.declare_dynamic_parameter("width", width)
        y0 = jnp.asarray(resolve(initial_output), float)
        self.declare_input_port()
        self.declare_discrete_state(default_value=y0)

        def follow(time, state, u, width):
            return jnp.clip(state.discrete_state, u - 0.5 * width, u + 0.5 * width)

        self.declare_periodic_update(follow, period=dt, offset=0.0)
        self.declare_output_port(lambda time, state, *u, **p: state.discrete_state, requires_inputs=False)


@block_info(
    category="nonlinear",
    summary="Ends the simulation when its input becomes true.",
    description="A terminal zero crossing: the run stops at the first time the input is true (located by "
                "bisection for a continuous condition; at t0 when it is already true then). Nonzero numbers "
                "count as true.",
    inputs=[PortDoc("in_0", "Boolean stop condition.", shape="()")],
    differentiable=False,
    example="Stop()",
)
class Stop(LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        # Armed by a one-shot update at t0, so a condition already true at the start stops the run there.
        self.declare_discrete_state(default_value=jnp.asarray(False))
        self.declare_periodic_update(lambda time, state, u: jnp.asarray(True), period=np.inf, offset=0.0)
        self.declare_zero_crossing(self._guard, direction="negative_then_non_negative", terminal=True, name="stop")

    def _guard(self, time, state, u):
        u = jnp.asarray(u)
        condition = jnp.any(u if u.dtype == jnp.bool_ else u != 0)
        return jnp.where(state.discrete_state & condition, 1.0, -1.0)
