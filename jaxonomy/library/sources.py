"""Sources: blocks with no data inputs that produce a signal of time.

Every discontinuity a source introduces is an event the solver stops at. Edges
at known times (a Step, Pulse edges, Sawtooth resets, DiscreteClock samples)
are periodic updates on the absolute clock (`absolute_time=True`) of a small
discrete state, so inside a simulation the output takes its left value up to
the edge (the solver step that ends there, and the updates of other blocks at
that instant, see it) and its right value from the edge on, and no solver step
straddles an edge.

Outside a simulation the output is the closed form at the context's time,
right-continuous as the block descriptions state: `Step(2, -1, 0.7)` evaluated
at `ctx.with_time(0.7)` gives -1. A one-shot update at t0 copies the closed
form at t0 into the state, so the simulator never reads the closed form
between ticks and a run may start at any t0.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import raise_block_error as _fail
from .base import SourceBlock

__all__ = ["Constant", "Step", "Ramp", "Sine", "Chirp", "Pulse", "Sawtooth", "Clock", "DiscreteClock", "Counter"]


def _static_float(block: LeafSystem, name: str, value) -> float:
    try:
        return float(np.asarray(resolve(value), dtype=float))
    except (TypeError, ValueError):
        _fail(block, f"{name}={value!r} must be a real number")


def _positive(block: LeafSystem, name: str, value) -> float:
    x = _static_float(block, name, value)
    if not (x > 0 and math.isfinite(x)):
        _fail(block, f"{name}={value!r} must be positive and finite")
    return x


class _Held(NamedTuple):
    """State of an edge source: whether an update has run yet, and the value it left."""

    ticked: Any
    value: Any


def _at(time):
    # Closed forms are right-continuous: at an edge they give the right value. A nanosecond's
    # margin keeps an edge time that rounds (0.3 / 0.1 = 2.9999999999999996) on its right side.
    return time + 1e-9 * jnp.maximum(1.0, jnp.abs(time))


def _declare_start(block: LeafSystem, callback) -> None:
    # A one-shot update at t0 (relative time, so it fires whatever t0 is) that latches the closed form.
    block.declare_periodic_update(callback, period=float("inf"), offset=0.0)


def _dtype(block: LeafSystem, dtype):
    if dtype is None:
        return None
    try:
        return jnp.dtype(dtype)
    except TypeError:
        _fail(block, f"dtype={dtype!r} is not a dtype; use e.g. 'float64', 'float32' or 'int32'")


@block_info(
    category="sources",
    summary="Outputs a constant value.",
    description="y(t) = value for all t. The value may be a scalar or an array and is a dynamic parameter.",
    parameters={
        "value": "The value to output (scalar or array).",
        "dtype": ParamDoc("Optional dtype of the output; the value's own dtype when omitted.", type="str"),
        "units": ParamDoc("Optional unit annotation of the output.", type="str"),
    },
    outputs=[PortDoc("out_0", "The constant value.", shape="shape of value")],
    example="Constant(1.5)",
    example_args={"value": 1.0},
)
class Constant(SourceBlock):
    def __init__(self, value, dtype=None, units=None, **kwargs):
        super().__init__(lambda t, value: value, **kwargs)
        self.declare_dynamic_parameter("value", value, dtype=dtype)
        self.output_ports[0].units = units

    def signal_time_scale(self, t0, tf, **params):
        return None  # constant: a guard on it needs no cap


@block_info(
    category="sources",
    summary="Steps from start_value to end_value at step_time.",
    description=(
        "y(t) = start_value for t < step_time, end_value from step_time on. The edge is an event: the solver "
        "stops exactly at step_time, every evaluation before it sees start_value and every one after it sees "
        "end_value. start_value and end_value are dynamic; step_time is static (it places the event)."
    ),
    parameters={
        "start_value": "Output before step_time (scalar or array).",
        "end_value": "Output from step_time on (scalar or array).",
        "step_time": ParamDoc("Time of the step (static).", unit="s"),
        "units": ParamDoc("Optional unit annotation of the output.", type="str"),
    },
    outputs=[PortDoc("out_0", "The step signal.", shape="broadcast of start_value and end_value")],
    example="Step(start_value=0.0, end_value=2.0, step_time=0.5)",
)
class Step(LeafSystem):
    def __init__(self, start_value=0.0, end_value=1.0, step_time=1.0, units=None, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("start_value", start_value)
        self.declare_dynamic_parameter("end_value", end_value)
        self.step_time = _static_float(self, "step_time", step_time)
        if math.isnan(self.step_time):
            _fail(self, "step_time=nan must be a time")
        self.declare_static_parameter("step_time", self.step_time)
        # (ticked, after): whether an update has run, and whether the step has happened.
        self.declare_discrete_state(default_value=_Held(False, False))
        _declare_start(self, lambda time, state, **p: _Held(True, self._after(time)))
        if math.isfinite(self.step_time):
            self.declare_periodic_update(self._flip, period=float("inf"), offset=self.step_time,
                                         absolute_time=True)
        self.declare_output_port(self._output, requires_inputs=False, units=units)

    @staticmethod
    def _flip(time, state, **params):
        return _Held(True, True)

    def _after(self, time):
        return _at(time) >= self.step_time

    def _output(self, time, state, **params):
        ticked, after = state.discrete_state
        after = jnp.where(ticked, after, self._after(time))
        return jnp.where(after, params["end_value"], params["start_value"])


@block_info(
    category="sources",
    summary="A ramp of given slope starting at start_time.",
    description=(
        "y(t) = start_value for t < start_time, start_value + slope * (t - start_time) after. The kink at "
        "start_time is an event, so the solver stops there."
    ),
    parameters={
        "start_value": "Output before start_time.",
        "slope": ParamDoc("Slope after start_time.", unit="1/s"),
        "start_time": ParamDoc("Time the ramp starts (static).", unit="s"),
        "units": ParamDoc("Optional unit annotation of the output.", type="str"),
    },
    outputs=[PortDoc("out_0", "The ramp signal.")],
    example="Ramp(start_value=0.0, slope=2.0, start_time=1.0)",
)
class Ramp(LeafSystem):
    def __init__(self, start_value=0.0, slope=1.0, start_time=1.0, units=None, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("start_value", start_value)
        self.declare_dynamic_parameter("slope", slope)
        self.start_time = _static_float(self, "start_time", start_time)
        if math.isnan(self.start_time):
            _fail(self, "start_time=nan must be a time")
        self.declare_static_parameter("start_time", self.start_time)
        self.declare_discrete_state(default_value=False)
        if math.isfinite(self.start_time):
            self.declare_periodic_update(lambda time, state, **p: True, period=float("inf"), offset=self.start_time,
                                         absolute_time=True)
        self.declare_output_port(self._output, requires_inputs=False, units=units)

    def _output(self, time, state, **params):
        return params["start_value"] + params["slope"] * jnp.maximum(time - self.start_time, 0.0)


@block_info(
    category="sources",
    summary="A sine wave: amplitude * sin(frequency * t + phase) + bias.",
    description="Frequency is in rad/s. All parameters are dynamic.",
    parameters={
        "amplitude": "Peak amplitude.",
        "frequency": ParamDoc("Angular frequency.", unit="rad/s"),
        "phase": ParamDoc("Phase at t = 0.", unit="rad"),
        "bias": "Constant added to the sine.",
        "units": ParamDoc("Optional unit annotation of the output.", type="str"),
    },
    outputs=[PortDoc("out_0", "The sine signal.")],
    example="Sine(amplitude=2.0, frequency=3.0)",
)
class Sine(SourceBlock):
    def __init__(self, amplitude=1.0, frequency=1.0, phase=0.0, bias=0.0, units=None, **kwargs):
        super().__init__(self._func, parameters=dict(amplitude=amplitude, frequency=frequency, phase=phase,
                                                     bias=bias), **kwargs)
        self.output_ports[0].units = units

    @staticmethod
    def _func(t, amplitude, frequency, phase, bias):
        return amplitude * jnp.sin(frequency * t + phase) + bias

    def signal_time_scale(self, t0, tf, **params):
        return 2 * jnp.pi / jnp.abs(params["frequency"])  # the period caps the steps of guards it feeds


_CHIRP_UNITS = ("hz", "rad/s")


@block_info(
    category="sources",
    summary="A linear chirp (swept cosine) from f0 at t = 0 to f1 at stop_time.",
    description=(
        "With units='hz' (default) y = cos(2*pi*(f0*t + (f1 - f0)*t**2/(2*stop_time)) + phi*pi/180), exactly "
        "scipy.signal.chirp(t, f0, stop_time, f1, method='linear', phi=phi) (phi in degrees). With "
        "units='rad/s' f0 and f1 are angular frequencies and phi is in radians: "
        "y = cos(f0*t + (f1 - f0)*t**2/(2*stop_time) + phi). The sweep continues past stop_time."
    ),
    parameters={
        "f0": ParamDoc("Frequency at t = 0.", unit="Hz or rad/s (see units)"),
        "f1": ParamDoc("Frequency at stop_time.", unit="Hz or rad/s (see units)"),
        "stop_time": ParamDoc("Time at which the frequency reaches f1.", unit="s"),
        "phi": ParamDoc("Phase offset: degrees with units='hz' (as scipy), radians with units='rad/s'.",
                        unit="deg or rad"),
        "units": ParamDoc("Frequency units.", choices=_CHIRP_UNITS),
    },
    outputs=[PortDoc("out_0", "The chirp signal.")],
    example="Chirp(f0=0.5, f1=5.0, stop_time=10.0)",
    example_args={"f0": 0.5, "f1": 5.0, "stop_time": 10.0},
)
class Chirp(SourceBlock):
    def __init__(self, f0, f1, stop_time, phi=0.0, units="hz", **kwargs):
        units_key = str(units).lower() if isinstance(units, str) else units
        super().__init__(self._hz if units_key == "hz" else self._rad, **kwargs)
        if units_key not in _CHIRP_UNITS:
            _fail(self, f"units={units!r} is not one of {list(_CHIRP_UNITS)}")
        if np.ndim(resolve(stop_time)) == 0 and not float(resolve(stop_time)) > 0:
            _fail(self, f"stop_time={stop_time!r} must be positive")
        for name, value in (("f0", f0), ("f1", f1), ("stop_time", stop_time), ("phi", phi)):
            self.declare_dynamic_parameter(name, value)
        self.declare_static_parameter("units", units_key)
        self._units = units_key

    @staticmethod
    def _hz(t, f0, f1, stop_time, phi):
        return jnp.cos(2 * jnp.pi * (f0 * t + 0.5 * (f1 - f0) / stop_time * t * t) + phi * (jnp.pi / 180.0))

    @staticmethod
    def _rad(t, f0, f1, stop_time, phi):
        return jnp.cos(f0 * t + 0.5 * (f1 - f0) / stop_time * t * t + phi)

    def signal_time_scale(self, t0, tf, **params):
        """The shortest period over [t0, tf]: the frequency is linear in t, so its largest magnitude is at an end."""
        f0, f1, stop = params["f0"], params["f1"], params["stop_time"]
        fmax = jnp.maximum(jnp.abs(f0 + (f1 - f0) * t0 / stop), jnp.abs(f0 + (f1 - f0) * tf / stop))
        cycle = 1.0 if self._units == "hz" else 2 * jnp.pi
        return cycle / fmax


@block_info(
    category="sources",
    summary="A periodic rectangular pulse train.",
    description=(
        "y = amplitude during the first pulse_width * period of each period, 0 otherwise; periods start at "
        "phase_delay + k * period (before a positive phase_delay the output is 0). Rising and falling edges "
        "are events, so the solver stops exactly at each edge. pulse_width is the duty cycle, a fraction of the "
        "period. amplitude is dynamic; pulse_width, period and phase_delay are static (they place the events)."
    ),
    parameters={
        "amplitude": "Value during the pulse.",
        "pulse_width": ParamDoc("Duty cycle: fraction of the period the output is high, in [0, 1]."),
        "period": ParamDoc("Period of the pulse train.", unit="s"),
        "phase_delay": ParamDoc("Time of the first rising edge.", unit="s"),
    },
    outputs=[PortDoc("out_0", "The pulse signal.")],
    example="Pulse(amplitude=1.0, pulse_width=0.25, period=2.0)",
)
class Pulse(LeafSystem):
    def __init__(self, amplitude=1.0, pulse_width=0.5, period=1.0, phase_delay=0.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("amplitude", amplitude)
        period = _positive(self, "period", period)
        width = _static_float(self, "pulse_width", pulse_width)
        if not 0.0 <= width <= 1.0:
            _fail(self, f"pulse_width={pulse_width!r} is a duty cycle and must lie in [0, 1]")
        delay = _static_float(self, "phase_delay", phase_delay)
        if not math.isfinite(delay):
            _fail(self, f"phase_delay={phase_delay!r} must be finite")
        self.declare_static_parameters(pulse_width=width, period=period, phase_delay=delay)
        self._period, self._delay, self._high = period, delay, width * period
        if width == 1.0 and delay > 0.0:
            self.declare_periodic_update(self._rise, period=float("inf"), offset=delay, absolute_time=True)
        elif 0.0 < width < 1.0:
            self.declare_periodic_update(self._rise, period=period, offset=delay % period, absolute_time=True)
            self.declare_periodic_update(self._fall, period=period, offset=(delay + self._high) % period,
                                         absolute_time=True)
        self.declare_discrete_state(default_value=_Held(False, False))
        _declare_start(self, lambda time, state, **p: _Held(True, self._is_high(time)))
        self.declare_output_port(self._output, requires_inputs=False)

    @staticmethod
    def _rise(time, state, **params):
        return _Held(True, True)

    @staticmethod
    def _fall(time, state, **params):
        return _Held(True, False)

    def _is_high(self, time):
        t = _at(time)
        phase = jnp.mod(t - self._delay, self._period)
        return (t >= self._delay) & (phase < self._high)

    def _output(self, time, state, **params):
        ticked, high = state.discrete_state
        high = jnp.where(ticked, high, self._is_high(time))
        return jnp.where(high, params["amplitude"], jnp.zeros_like(params["amplitude"]))


@block_info(
    category="sources",
    summary="A sawtooth wave rising from 0 to amplitude once per period.",
    description=(
        "y = amplitude * frequency * (t - t_r), where t_r is the latest reset time phase_delay + k/frequency "
        "(any integer k, so the wave is periodic for all t). Each reset is an event: the output reaches "
        "amplitude just before it and restarts at 0 from it. frequency is in Hz and, with phase_delay, static; "
        "amplitude is dynamic."
    ),
    parameters={
        "amplitude": "Peak value reached at the end of each period.",
        "frequency": ParamDoc("Number of periods per second.", unit="Hz"),
        "phase_delay": ParamDoc("A reset time; the others are phase_delay + k / frequency.", unit="s"),
    },
    outputs=[PortDoc("out_0", "The sawtooth signal.")],
    example="Sawtooth(amplitude=2.0, frequency=0.5, phase_delay=0.0)",
)
class Sawtooth(LeafSystem):
    def __init__(self, amplitude=1.0, frequency=0.5, phase_delay=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("amplitude", amplitude)
        frequency = _positive(self, "frequency", frequency)
        delay = _static_float(self, "phase_delay", phase_delay)
        if not math.isfinite(delay):
            _fail(self, f"phase_delay={phase_delay!r} must be finite")
        self.declare_static_parameters(frequency=frequency, phase_delay=delay)
        self.period, self._delay = 1.0 / frequency, delay
        # The discrete state holds the time of the latest reset.
        self.declare_discrete_state(default_value=_Held(False, 0.0))
        _declare_start(self, lambda time, state, **p: _Held(True, self._last_reset(time)))
        self.declare_periodic_update(lambda time, state, **p: _Held(True, time), period=self.period,
                                     offset=delay % self.period, absolute_time=True)
        self.declare_output_port(self._output, requires_inputs=False)

    def _last_reset(self, time):
        return self._delay + self.period * jnp.floor((_at(time) - self._delay) / self.period)

    def _output(self, time, state, **params):
        ticked, last = state.discrete_state
        return params["amplitude"] * (time - jnp.where(ticked, last, self._last_reset(time))) / self.period


@block_info(
    category="sources",
    summary="Outputs the simulation time.",
    description="y(t) = t, cast to dtype when one is given.",
    parameters={"dtype": ParamDoc("Optional dtype of the output (default float64).", type="str")},
    outputs=[PortDoc("out_0", "The time t.", shape="scalar")],
    example="Clock()",
)
class Clock(LeafSystem):
    def __init__(self, dtype=None, **kwargs):
        super().__init__(**kwargs)
        self._dtype = _dtype(self, dtype)
        self.declare_output_port(self._output, requires_inputs=False)

    def _output(self, time, state, **params):
        return jnp.asarray(time, dtype=self._dtype)


@block_info(
    category="sources",
    summary="Outputs the time of the latest sample, held between samples.",
    description=(
        "Samples the time at start_time + k * dt (k = 0, 1, ... on the absolute clock) and holds it until the "
        "next sample; before start_time the output is start_time."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "dtype": ParamDoc("Optional dtype of the output (default float64).", type="str"),
        "start_time": ParamDoc("Time of the first sample.", unit="s"),
    },
    outputs=[PortDoc("out_0", "The sampled time.", shape="scalar")],
    example="DiscreteClock(dt=0.1)",
    example_args={"dt": 0.1},
)
class DiscreteClock(LeafSystem):
    def __init__(self, dt, dtype=None, start_time=0, **kwargs):
        super().__init__(**kwargs)
        dt = _positive(self, "dt", dt)
        start = _static_float(self, "start_time", start_time)
        if not math.isfinite(start):
            _fail(self, f"start_time={start_time!r} must be finite")
        self._dtype = _dtype(self, dtype) or jnp.dtype(jnp.float64)
        self.declare_static_parameters(dt=dt, start_time=start)
        self._dt, self._start = dt, start
        self.declare_discrete_state(default_value=_Held(False, start))
        _declare_start(self, lambda time, state, **p: _Held(True, self._latest_sample(time)))
        self.declare_periodic_update(lambda time, state, **p: _Held(True, time), period=dt, offset=start,
                                     absolute_time=True)
        self.declare_output_port(self._output, requires_inputs=False)

    def _latest_sample(self, time):
        k = jnp.maximum(jnp.floor((_at(time) - self._start) / self._dt), 0.0)
        return jnp.asarray(self._start + k * self._dt, jnp.float64)

    def _output(self, time, state, **params):
        ticked, sample = state.discrete_state
        return jnp.asarray(jnp.where(ticked, sample, self._latest_sample(time)), dtype=self._dtype)


@block_info(
    category="sources",
    summary="Counts the samples at which its trigger input is true.",
    description=(
        "Every dt (from t0) the count grows by increment when the trigger input is true (non-zero). With "
        "max_count set the count saturates at max_count, or with reset_on_max=True wraps back to "
        "initial_count once it would exceed max_count. The output is the int32 count, held between samples "
        "(it includes the sample just taken)."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "initial_count": ParamDoc("Count before the first sample, and the value it wraps back to.", type="int"),
        "increment": ParamDoc("Amount added per triggered sample.", type="int"),
        "max_count": ParamDoc("Optional upper limit of the count.", type="int"),
        "reset_on_max": "Wrap to initial_count instead of saturating when max_count would be exceeded.",
    },
    inputs=[PortDoc("in_0", "Trigger: counted when true (non-zero) at a sample.", shape="scalar")],
    outputs=[PortDoc("out_0", "The count (int32).", shape="scalar")],
    differentiable=False,
    example="Counter(dt=0.1, max_count=5, reset_on_max=True)",
    example_args={"dt": 0.1},
)
class Counter(LeafSystem):
    def __init__(self, dt, initial_count=0, increment=1, max_count=None, reset_on_max=False, **kwargs):
        super().__init__(**kwargs)
        dt = _positive(self, "dt", dt)
        initial = self._int(initial_count, "initial_count")
        increment = self._int(increment, "increment")
        limit = None if max_count is None else self._int(max_count, "max_count")
        if limit is not None and limit < initial:
            _fail(self, f"max_count={limit} is below initial_count={initial}; raise max_count")
        if reset_on_max and limit is None:
            _fail(self, "reset_on_max=True needs max_count; set max_count or drop reset_on_max")
        self.declare_static_parameters(dt=dt, initial_count=initial, max_count=limit, reset_on_max=bool(reset_on_max))
        self.declare_dynamic_parameter("increment", increment, dtype=jnp.int32)
        self._initial, self._limit, self._wrap = initial, limit, bool(reset_on_max)
        self.declare_input_port()
        self.declare_discrete_state(default_value=initial, dtype=jnp.int32)
        self.declare_periodic_update(self._update, period=dt, offset=0.0)
        self.declare_output_port(lambda time, state, *u, **p: state.discrete_state, requires_inputs=False)

    def _int(self, value, name: str) -> int:
        value = resolve(value)
        if isinstance(value, bool) or not float(value).is_integer():
            _fail(self, f"{name}={value!r} must be an integer")
        return int(value)

    def _update(self, time, state, trigger, **params):
        count = state.discrete_state
        nxt = jnp.where(jnp.asarray(trigger).astype(bool), count + params["increment"], count)
        if self._limit is not None:
            nxt = jnp.where(nxt > self._limit, self._initial if self._wrap else self._limit, nxt)
        return nxt.astype(jnp.int32)
