"""Time delays: `TransportDelay`, `VariableTransportDelay`, `ShiftRegister`, `MaskedDelayBuffer`.

The transport delays sample their input every dt into a ring buffer of
(time, value) pairs and output u(t - delay) by interpolating between the
stored samples, as a continuous function of t: the output never reads the
input directly (no feedthrough from u), so a delay can close a feedback loop.
Before the first sample has aged by the delay the output is
`initial_output`; the switch to the delayed signal is a located event.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..framework.allocation import check_elements
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import block_error as _error
from .discrete import check_period

__all__ = ["TransportDelay", "VariableTransportDelay", "ShiftRegister", "MaskedDelayBuffer"]


class DelayBuffer(NamedTuple):
    """Ring buffer of samples: `times[head]`, `values[head]` is the newest; `count` are filled."""

    times: Any
    values: Any
    head: Any
    count: Any


class _SampledDelay(LeafSystem):
    """Shared machinery: the ring buffer, its update and the interpolated read-out."""

    def _declare_buffer(self, dt: float, length: int, initial_output) -> None:
        check_elements(self, f"a history of {int(length)} samples (delay / dt)", 2.0 * length,
                       "Use a larger dt or a shorter delay")
        self._length = int(length)
        self.declare_static_parameters(dt=dt, history_length=self._length)
        self.declare_dynamic_parameter("initial_output", initial_output)
        n = self._length
        self.declare_discrete_state(default_value=lambda u, *rest: DelayBuffer(
            jnp.zeros((n,)), jnp.zeros((n,) + jnp.shape(u)), jnp.zeros((), jnp.int64), jnp.zeros((), jnp.int64)))
        self.declare_periodic_update(self._store, period=dt, offset=0.0)

    def _store(self, time, state, u, *rest, **params):
        buf = state.discrete_state
        head = (buf.head + 1) % self._length
        return DelayBuffer(buf.times.at[head].set(time), buf.values.at[head].set(u), head,
                           jnp.minimum(buf.count + 1, self._length))

    def _chronological(self, buf: DelayBuffer):
        n = self._length
        order = (buf.head + 1 + jnp.arange(n)) % n  # oldest first
        valid = jnp.arange(n) >= n - buf.count
        return jnp.where(valid, buf.times[order], -jnp.inf), buf.values[order], valid

    def _first_time(self, buf: DelayBuffer):
        times, _, valid = self._chronological(buf)
        return jnp.where(buf.count > 0, times[jnp.argmax(valid)], jnp.inf)

    def _read(self, buf: DelayBuffer, target, initial_output, linear: bool = True):
        """u(target) from the buffer: interpolated between samples, the newest sample after it,
        `initial_output` before the oldest."""
        if not isinstance(buf, DelayBuffer):  # placeholder while deferred defaults are resolved
            return buf
        times, values, valid = self._chronological(buf)
        n = self._length
        j = jnp.clip(jnp.searchsorted(times, target, side="right") - 1, 0, n - 1)
        before = (buf.count == 0) | (target < times[jnp.argmax(valid)])
        lo = values[j]
        if linear:
            k = jnp.minimum(j + 1, n - 1)
            span = times[k] - times[j]
            frac = jnp.where((k > j) & (span > 0), (target - times[j]) / jnp.where(span > 0, span, 1.0), 0.0)
            frac = jnp.clip(frac, 0.0, 1.0)
            frac = frac.reshape(frac.shape + (1,) * (lo.ndim - frac.ndim))
            lo = lo + frac * (values[k] - lo)
        init = jnp.broadcast_to(jnp.asarray(initial_output, lo.dtype), lo.shape)
        return jnp.where(before, init, lo)


@block_info(
    category="dynamics",
    summary="Delays its input by a fixed time: y(t) = u(t - delay_seconds).",
    description=(
        "The input is sampled every dt (delay_seconds >= dt) into a buffer of history_length samples and read "
        "out by linear interpolation, so a piecewise-linear input with breakpoints on the sample grid is "
        "delayed exactly and a smooth one with error O(dt^2 u''). y = initial_output until t0 + delay_seconds; "
        "that switch is a located event."
    ),
    parameters={
        "dt": ParamDoc("Sample period of the stored history.", unit="s"),
        "delay_seconds": ParamDoc("Delay (>= dt; a dynamic parameter up to the buffer's span).", unit="s"),
        "initial_output": "Output before the delayed signal is available.",
        "history_length": ParamDoc("Samples kept; default ceil(delay_seconds / dt) + 2.", type="int"),
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "u(t - delay_seconds).", shape="shape of u")],
    example="TransportDelay(dt=0.01, delay_seconds=0.5)",
    example_args={"dt": 0.01, "delay_seconds": 0.5},
)
class TransportDelay(_SampledDelay):
    def __init__(self, dt, delay_seconds, initial_output=0.0, history_length=None, **kwargs):
        super().__init__(**kwargs)
        dt = check_period(self, "dt", dt)
        delay = float(resolve(delay_seconds))
        if not (math.isfinite(delay) and delay >= dt * (1 - 1e-9)):
            raise _error(self, f"delay_seconds={delay_seconds!r} must be at least dt={dt!r}; use a smaller dt "
                               "for a shorter delay")
        needed = math.ceil(delay / dt - 1e-9) + 1
        length = needed + 1 if history_length is None else int(resolve(history_length))
        if length < needed:
            raise _error(self, f"history_length={history_length!r} is too short for delay_seconds={delay!r} at "
                               f"dt={dt!r}; it needs at least {needed} samples")
        self._declare_buffer(dt, length, initial_output)
        self.declare_dynamic_parameter("delay_seconds", delay)
        self.declare_input_port()
        self.declare_output_port(
            lambda t, s, *u, delay_seconds, initial_output: self._read(s.discrete_state, t - delay_seconds,
                                                                       initial_output),
            requires_inputs=False)
        self.declare_zero_crossing(self._start_guard, direction="negative_then_non_negative", name="start")

    def _start_guard(self, time, state, *inputs, delay_seconds, **params):
        return jnp.where(state.discrete_state.count > 0, time - delay_seconds - self._first_time(state.discrete_state),
                         -1.0)


@block_info(
    category="dynamics",
    summary="Delays its input by a time given on a second input: y(t) = u(t - tau(t)).",
    description=(
        "Like TransportDelay, with the delay read from the input 'tau' and clipped to [0, max_delay_seconds]. "
        "method 'linear' interpolates between samples, 'zero_order_hold' takes the last sample at or before "
        "t - tau. A delay shorter than dt reads the newest sample. The output depends directly on tau, not "
        "on u."
    ),
    parameters={
        "dt": ParamDoc("Sample period of the stored history.", unit="s"),
        "max_delay_seconds": ParamDoc("Largest delay the buffer covers.", unit="s"),
        "initial_output": "Output before the delayed signal is available.",
        "history_length": ParamDoc("Samples kept; default ceil(max_delay_seconds / dt) + 2.", type="int"),
        "method": ParamDoc("Read-out between samples.", choices=("linear", "zero_order_hold")),
    },
    inputs=[PortDoc("in_0", "Signal u."), PortDoc("tau", "Delay in seconds.", shape="()")],
    outputs=[PortDoc("out_0", "u(t - tau).", shape="shape of u")],
    example="VariableTransportDelay(dt=0.01, max_delay_seconds=1.0)",
    example_args={"dt": 0.01, "max_delay_seconds": 1.0},
)
class VariableTransportDelay(_SampledDelay):
    _METHODS = ("linear", "zero_order_hold")

    def __init__(self, dt, max_delay_seconds, initial_output=0.0, history_length=None, method="linear", **kwargs):
        super().__init__(**kwargs)
        dt = check_period(self, "dt", dt)
        max_delay = float(resolve(max_delay_seconds))
        if not (math.isfinite(max_delay) and max_delay > 0):
            raise _error(self, f"max_delay_seconds={max_delay_seconds!r} must be positive and finite")
        if method not in self._METHODS:
            raise _error(self, f"method={method!r} is not one of {list(self._METHODS)}")
        needed = math.ceil(max_delay / dt - 1e-9) + 1
        length = needed + 1 if history_length is None else int(resolve(history_length))
        if length < needed:
            raise _error(self, f"history_length={history_length!r} is too short for max_delay_seconds="
                               f"{max_delay!r} at dt={dt!r}; it needs at least {needed} samples")
        self._declare_buffer(dt, length, initial_output)
        self.declare_static_parameter("method", method)
        self._max_delay, self._linear = max_delay, method == "linear"
        self.declare_input_port()
        self.declare_input_port("tau")
        self.declare_output_port(self._output, requires_inputs=[1])
        self.declare_zero_crossing(self._start_guard, direction="negative_then_non_negative", name="start")

    def _tau(self, tau):
        return jnp.clip(jnp.asarray(tau, float), 0.0, self._max_delay)

    def _output(self, time, state, u, tau, initial_output):
        return self._read(state.discrete_state, time - self._tau(tau), initial_output, self._linear)

    def _start_guard(self, time, state, u, tau, **params):
        first = self._first_time(state.discrete_state)
        return jnp.where(state.discrete_state.count > 0, time - self._tau(tau) - first, -1.0)


def _signal_default(block: LeafSystem, name: str, value, shape) -> jnp.ndarray:
    shape = () if shape is None else tuple(int(n) for n in np.reshape(shape, -1))
    if value is None:
        return jnp.zeros(shape)
    arr = jnp.asarray(resolve(value), float)
    try:
        return jnp.broadcast_to(arr, shape)
    except ValueError:
        raise _error(block, f"{name}={value!r} does not broadcast to signal_shape={shape}") from None


def _output_form(block, output, choices=("delayed", "buffer")) -> str:
    output = resolve(output)
    if output not in choices:
        raise _error(block, f"output={output!r} is not one of {choices}: 'delayed' outputs one delayed sample "
                            "(Jaxonomy 3.1), 'buffer' the stored samples")
    return output


@block_info(
    category="dynamics",
    summary="A delay line of n_steps samples (or the register of the last n_steps samples).",
    description=(
        "Every dt the register shifts by one and takes in u(t_k). With output='delayed' (the default, as "
        "Jaxonomy 3.1) the output is the sample taken n_steps ticks earlier, y(t_k) = u(t_{k - n_steps}), held "
        "between ticks (initial_value until the register is full). With output='buffer' it is the register "
        "after the update, newest first: y[0] = u[k], y[i] = u[k - i]; slots not filled yet hold initial_value."
    ),
    parameters={
        "n_steps": ParamDoc("Number of samples kept (the delay in ticks).", type="int"),
        "signal_shape": ParamDoc("Shape of one sample.", type="array"),
        "initial_value": "Value of unfilled slots (broadcast to signal_shape); zeros when None.",
        "dt": ParamDoc("Sample period.", unit="s"),
        "output": ParamDoc("'delayed' (one delayed sample) or 'buffer' (the whole register).",
                           choices=("delayed", "buffer")),
    },
    inputs=[PortDoc("in_0", "Signal u of shape signal_shape.")],
    outputs=[PortDoc("out_0", "The delayed sample, or the register.",
                     shape="signal_shape, or (n_steps,) + signal_shape for output='buffer'")],
    example="ShiftRegister(n_steps=4, dt=0.1)",
    example_args={"n_steps": 4},
)
class ShiftRegister(LeafSystem):
    def __init__(self, n_steps, signal_shape=(), initial_value=None, dt=0.01, output="delayed", **kwargs):
        super().__init__(**kwargs)
        self.output = _output_form(self, output)
        dt = check_period(self, "dt", dt)
        n = int(resolve(n_steps))
        if n < 1:
            raise _error(self, f"n_steps={n_steps!r} must be at least 1")
        sample = _signal_default(self, "initial_value", initial_value, signal_shape)
        check_elements(self, f"n_steps={n}", float(n) * max(1, int(np.prod(sample.shape))), "Use fewer steps")
        self.declare_static_parameters(n_steps=n, dt=dt, output=self.output)
        register = jnp.broadcast_to(sample, (n,) + sample.shape)
        self.declare_input_port()
        self.declare_discrete_state(default_value=register)

        def shift(time, state, u):
            x = state.discrete_state
            return jnp.concatenate([jnp.reshape(jnp.asarray(u, x.dtype), (1,) + x.shape[1:]), x[:-1]], axis=0)

        if self.output == "delayed":
            # Sampled at each tick before the shift (declared first), when the oldest slot holds u(t_{k-n}).
            self.declare_output_port(lambda t, s, *u: s.discrete_state[-1], period=dt, offset=0.0,
                                     default_value=register[-1], requires_inputs=False)
        self.declare_periodic_update(shift, period=dt, offset=0.0)
        if self.output == "buffer":
            self.declare_output_port(lambda t, s, *u: s.discrete_state, requires_inputs=False)


class MaskedBuffer(NamedTuple):
    values: Any
    mask: Any


@block_info(
    category="dynamics",
    summary="A variable delay of up to max_steps samples (or the stored samples with a mask).",
    description=(
        "Every dt the buffer shifts by one and takes in u(t_k). With output='delayed' (the default, as "
        "Jaxonomy 3.1) the inputs are (u, delay_steps) and the output is the sample taken d ticks earlier, "
        "y(t_k) = u(t_{k - d}) with d = delay_steps(t_k) rounded and clipped to [1, max_steps], held between "
        "ticks (0 before that sample exists). With output='buffer' the one input is u, out_0 is the buffer after "
        "the update, newest first, and out_1 a boolean mask, true for slots that hold a sample (the first k + 1 "
        "after k + 1 ticks). Empty slots are 0."
    ),
    parameters={
        "max_steps": ParamDoc("Number of samples kept (the longest delay in ticks).", type="int"),
        "signal_shape": ParamDoc("Shape of one sample.", type="array"),
        "dt": ParamDoc("Sample period.", unit="s"),
        "output": ParamDoc("'delayed' (inputs u, delay_steps; one output) or 'buffer' (input u; samples and "
                           "mask).", choices=("delayed", "buffer")),
    },
    inputs=[PortDoc("in_0", "Signal u of shape signal_shape."),
            PortDoc("delay_steps", "Delay in ticks, 1..max_steps (output='delayed' only).", shape="()")],
    outputs=[PortDoc("out_0", "The delayed sample; or the samples, newest first (output='buffer').",
                     shape="signal_shape, or (max_steps,) + signal_shape"),
             PortDoc("out_1", "Which slots are filled (output='buffer' only).", shape="(max_steps,)")],
    example="MaskedDelayBuffer(max_steps=8, dt=0.1)",
    example_args={"max_steps": 8},
)
class MaskedDelayBuffer(LeafSystem):
    def __init__(self, max_steps, signal_shape=(), dt=0.01, output="delayed", **kwargs):
        super().__init__(**kwargs)
        self.output = _output_form(self, output)
        dt = check_period(self, "dt", dt)
        n = int(resolve(max_steps))
        if n < 1:
            raise _error(self, f"max_steps={max_steps!r} must be at least 1")
        sample = _signal_default(self, "signal_shape", None, signal_shape)
        check_elements(self, f"max_steps={n}", float(n) * (1 + int(np.prod(sample.shape))), "Use fewer steps")
        self.declare_static_parameters(max_steps=n, dt=dt, output=self.output)
        empty = MaskedBuffer(jnp.zeros((n,) + sample.shape), jnp.zeros((n,), bool))
        self.declare_input_port()
        if self.output == "delayed":
            self.declare_input_port("delay_steps")
        self.declare_discrete_state(default_value=empty)

        def shift(time, state, u, *delay):
            values, mask = state.discrete_state
            u = jnp.reshape(jnp.asarray(u, values.dtype), (1,) + values.shape[1:])
            return MaskedBuffer(jnp.concatenate([u, values[:-1]], axis=0),
                                jnp.concatenate([jnp.ones((1,), bool), mask[:-1]]))

        if self.output == "delayed":
            def delayed(t, s, u, delay_steps):
                # Before the shift (declared first) slot i holds u(t_{k-1-i}); slot d - 1 is d ticks old.
                d = jnp.clip(jnp.round(jnp.reshape(jnp.asarray(delay_steps, float), ())), 1, n).astype(int)
                return s.discrete_state.values[d - 1]

            self.declare_output_port(delayed, period=dt, offset=0.0, default_value=empty.values[0],
                                     requires_inputs=[1])
        self.declare_periodic_update(shift, period=dt, offset=0.0)
        if self.output == "buffer":
            self.declare_output_port(lambda t, s, *u: s.discrete_state.values, requires_inputs=False)
            self.declare_output_port(lambda t, s, *u: s.discrete_state.mask, requires_inputs=False)
