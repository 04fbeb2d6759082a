"""Integrators: the continuous `Integrator` and the forward-Euler `IntegratorDiscrete`.

Every discontinuity of the continuous integrator is a located event: a rising
reset trigger, a change of the hold input, and each element of the state
reaching a limit or leaving it. Limits work per element through a discrete
"limit flag" (+1 held at the upper limit, -1 at the lower one, 0 free), so the
solver integrates freely up to the crossing, the event pins the state to the
limit exactly, and a second event releases it when the input turns back.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import block_error as _error
from .discrete import check_period

__all__ = ["Integrator", "IntegratorDiscrete"]

# Leaving a limit needs the input strictly pointing back inside; the bias keeps u == 0 at the limit.
_LEAVE_BIAS = 1e-300
# Guard values while a limit event cannot apply, chosen so that switching a guard on or off never
# looks like a crossing (a reset can flip flags, and the loop checks guards again after every reset):
# "reach" reads -1 while held on its own limit (it reads 0 right after the release), "leave" +1 while free.
_HELD_HERE = -1.0
_FREE = 1.0

_COMMON_DOCS = {
    "initial_state": "x(t0); fixes the shape of the state (a scalar stays a scalar). Also the reset value when "
                     "enable_external_reset is off.",
    "enable_reset": "Add the input 'reset_trigger'. Integrator: a level reset (the state is set to the reset value "
                    "at the rising edge and held there while the trigger stays true). IntegratorDiscrete: the "
                    "state is reset at each rising edge.",
    "enable_limits": "Keep the state within [lower_limit, upper_limit].",
    "lower_limit": "Lower limit (scalar or per element); None for none.",
    "upper_limit": "Upper limit (scalar or per element); None for none.",
    "enable_hold": "Add the input 'hold': while it is true the state does not change.",
    "enable_external_reset": "Add the input 'reset_value' giving the value to reset to (needs enable_reset).",
    "dtype": ParamDoc("Optional dtype of the output.", type="str"),
}

_PORTS = [
    PortDoc("in_0", "Rate of change u (broadcast to the state's shape)."),
    PortDoc("reset_trigger", "Boolean; resets the state (a level reset in Integrator, a rising edge in "
                             "IntegratorDiscrete; only with enable_reset)."),
    PortDoc("reset_value", "Value to reset to (only with enable_external_reset)."),
    PortDoc("hold", "Boolean; true freezes the state (only with enable_hold)."),
]


class IntegratorState(NamedTuple):
    """Discrete part of `Integrator`'s state."""

    limit_flags: Any  # per element: +1 held at the upper limit, -1 at the lower, 0 free
    last_reset_time: Any
    in_zeno: Any


class DiscreteIntegratorState(NamedTuple):
    """State of `IntegratorDiscrete` with a reset trigger, before the tick at t_k: x[k] (before a reset at
    t_k) and the trigger seen at the previous tick. Without a reset trigger the state is x[k] itself, a
    plain array with the dtype of initial_state (as Jaxonomy 3.1)."""

    x: Any
    last_trigger: Any


def _truthy(value) -> jnp.ndarray:
    value = jnp.asarray(value)
    return value if value.dtype == jnp.bool_ else value != 0


class _IntegratorBase(LeafSystem):
    _keeps_initial_dtype = False  # IntegratorDiscrete: True

    def _declare_common(self, initial_state, enable_reset, enable_limits, lower_limit, upper_limit, enable_hold,
                        enable_external_reset):
        if enable_external_reset and not enable_reset:
            raise _error(self, "enable_external_reset=True needs enable_reset=True (the reset_value input is read "
                               "when the reset trigger rises)")
        x0 = np.asarray(resolve(initial_state))
        # A floating initial_state keeps its dtype for the discrete integrator (float32 stays float32, as
        # Jaxonomy 3.1); anything else, and the continuous state, is float64.
        keep = self._keeps_initial_dtype and np.issubdtype(x0.dtype, np.floating)
        x0 = x0 if keep else x0.astype(float)
        self.declare_dynamic_parameter("initial_state", x0)
        self._shape = x0.shape
        self._limits = bool(enable_limits)
        if self._limits:
            lower = -np.inf if lower_limit is None else np.asarray(resolve(lower_limit), dtype=float)
            upper = np.inf if upper_limit is None else np.asarray(resolve(upper_limit), dtype=float)
            for name, value in (("lower_limit", lower), ("upper_limit", upper)):
                try:
                    np.broadcast_to(value, x0.shape)
                except ValueError:
                    raise _error(self, f"{name}={value!r} does not broadcast to the state's shape {x0.shape}") from None
            if np.any(np.asarray(lower) > np.asarray(upper)):
                raise _error(self, f"lower_limit={lower_limit!r} is above upper_limit={upper_limit!r}; swap them")
            if np.any(x0 < lower) or np.any(x0 > upper):
                raise _error(self, f"initial_state={initial_state!r} is outside [lower_limit, upper_limit] = "
                                   f"[{lower_limit!r}, {upper_limit!r}]")
            self.declare_dynamic_parameter("lower_limit", lower)
            self.declare_dynamic_parameter("upper_limit", upper)
            self._has_lower = lower_limit is not None
            self._has_upper = upper_limit is not None
        self._port = {"u": self.declare_input_port()}
        if enable_reset:
            self._port["trigger"] = self.declare_input_port("reset_trigger")
        if enable_external_reset:
            self._port["value"] = self.declare_input_port("reset_value")
        if enable_hold:
            self._port["hold"] = self.declare_input_port("hold")
        self.declare_static_parameters(enable_reset=bool(enable_reset), enable_limits=self._limits,
                                       enable_hold=bool(enable_hold),
                                       enable_external_reset=bool(enable_external_reset))

    def _input(self, inputs, key, default=None):
        index = self._port.get(key)
        return default if index is None else inputs[index]

    def _clip(self, x, params):
        if not self._limits:
            return x
        return jnp.clip(x, params["lower_limit"], params["upper_limit"])

    def _reset_target(self, inputs, params):
        value = self._input(inputs, "value", params["initial_state"])
        return jnp.broadcast_to(jnp.asarray(value, float), self._shape)


@block_info(
    category="dynamics",
    summary="Integrates its input: x' = u, y = x.",
    description=(
"Continuous integrator with optional reset, per-element limits and a hold input. The reset is a level "
        "reset, as Simulink's: at the rising edge of 'reset_trigger' the state is set to the reset value "
        "('reset_value', or initial_state, read at the edge) and held there while the trigger stays true; when "
        "it falls the state integrates again from the held value. The reset value is read once, at the edge, "
        "so it may depend on the state itself (a bouncing ball's -e v). A trigger already true at t0 holds initial_state. Reaching a limit and leaving it again are "
        "located events, as are the trigger's edges and hold changes, so the solver never steps across them. "
        "Zeno protection: when two rising edges come closer than zeno_tolerance the integrator keeps its state "
        "(or, with reset_on_enter_zeno, resets once more) and stops integrating until the reset trigger falls."
    ),
    parameters={
        **_COMMON_DOCS,
        "zeno_tolerance": ParamDoc("Two resets closer than this enter Zeno hold.", unit="s"),
        "reset_on_enter_zeno": "Apply the reset once more when entering Zeno hold (else keep the state).",
    },
    inputs=_PORTS,
    outputs=[PortDoc("out_0", "The state x (clipped to the limits).", shape="shape of initial_state")],
    example="Integrator(initial_state=0.0, enable_limits=True, lower_limit=-1.0, upper_limit=1.0)",
    example_args={"initial_state": 0.0},
)
class Integrator(_IntegratorBase):
    def __init__(self, initial_state, enable_reset=False, enable_limits=False, lower_limit=None, upper_limit=None,
                 enable_hold=False, enable_external_reset=False, zeno_tolerance=1e-6, reset_on_enter_zeno=False,
                 dtype=None, **kwargs):
        super().__init__(**kwargs)
        self._declare_common(initial_state, enable_reset, enable_limits, lower_limit, upper_limit, enable_hold,
                             enable_external_reset)
        if not float(resolve(zeno_tolerance)) >= 0:
            raise _error(self, f"zeno_tolerance={zeno_tolerance!r} must be a non-negative time in seconds")
        self.declare_dynamic_parameter("zeno_tolerance", float(resolve(zeno_tolerance)))
        self.declare_static_parameter("reset_on_enter_zeno", bool(reset_on_enter_zeno))
        self._dtype = dtype
        self._reset_on_zeno = bool(reset_on_enter_zeno)
        x0 = self._dynamic_parameters["initial_state"]
        self.declare_continuous_state(default_value=x0, ode=self._ode)
        n = int(np.prod(self._shape, dtype=int))
        # Discrete state: (limit flag per element, time of the last reset, in Zeno hold).
        self.declare_discrete_state(default_value=IntegratorState(jnp.zeros(self._shape, jnp.int64),
                                                                  jnp.asarray(-jnp.inf), jnp.asarray(False)))
        self.declare_output_port(self._output, requires_inputs=False)
        if self._limits:
            # Set the flags from x(t0) once, so a state that starts on a limit and is pushed out stays put.
            self.declare_periodic_update(self._initial_flags, period=np.inf, offset=0.0)
            for i in range(n):
                if self._has_upper:
                    self._declare_limit_events(i, +1)
                if self._has_lower:
                    self._declare_limit_events(i, -1)
        if enable_reset:
            self.declare_zero_crossing(self._trigger_guard, self._reset, direction="negative_then_non_negative",
                                       name="reset")
            self.declare_zero_crossing(self._trigger_guard, self._release, direction="positive_then_non_positive",
                                       name="release")
        if enable_hold:
            self.declare_zero_crossing(lambda t, s, *u, **p: jnp.where(_truthy(self._input(u, "hold")), 1.0, -1.0),
                                       direction="crosses_zero", name="hold")

    # -- dynamics -----------------------------------------------------------------
    def _u(self, inputs):
        return jnp.broadcast_to(jnp.asarray(inputs[self._port["u"]], float), self._shape)

    def _ode(self, time, state, *inputs, **params):
        u = self._u(inputs)
        flags, _, zeno = state.discrete_state
        # Held on a limit until the release event: the step that contains the release then
        # integrates exactly nothing, so the state at the event is the limit itself.
        frozen = (flags != 0) | zeno
        if "trigger" in self._port:  # level reset: held at the reset value while the trigger is true
            frozen = frozen | _truthy(self._input(inputs, "trigger"))
        if "hold" in self._port:
            frozen = frozen | _truthy(self._input(inputs, "hold"))
        return jnp.where(frozen, 0.0, u)

    def _output(self, time, state, *inputs, **params):
        y = self._clip(state.continuous_state, params)
        return y if self._dtype is None else jnp.asarray(y, self._dtype)

    def _flags_at(self, x, u, params):
        """+1 where x sits on the upper limit and u pushes up, -1 likewise below, else 0."""
        upper = jnp.broadcast_to(params["upper_limit"], self._shape)
        lower = jnp.broadcast_to(params["lower_limit"], self._shape)
        return jnp.where((x >= upper) & (u > 0), 1, jnp.where((x <= lower) & (u < 0), -1, 0)).astype(jnp.int64)

    def _initial_flags(self, time, state, *inputs, **params):
        flags, last, zeno = state.discrete_state
        return IntegratorState(self._flags_at(state.continuous_state, self._u(inputs), params), last, zeno)

    # -- limit events ---------------------------------------------------------------
    def _declare_limit_events(self, i: int, side: int) -> None:
        name = "upper" if side == 1 else "lower"
        key = f"{name}_limit"

        def element(a):
            return jnp.reshape(jnp.broadcast_to(a, self._shape), (-1,))[i]

        def enter_guard(time, state, *inputs, **params):
            flag = element(state.discrete_state[0])
            gap = side * (element(params[key]) - element(state.continuous_state))
            return jnp.where(flag == side, _HELD_HERE, gap)

        def enter(time, state, *inputs, **params):
            flags, last, zeno = state.discrete_state
            x = jnp.reshape(state.continuous_state, (-1,)).at[i].set(element(params[key]))
            flags = jnp.reshape(flags, (-1,)).at[i].set(side).reshape(self._shape)
            state = state.with_continuous_state(x.reshape(self._shape))
            return state.with_discrete_state(IntegratorState(flags, last, zeno))

        def leave_guard(time, state, *inputs, **params):
            flag = element(state.discrete_state[0])
            return jnp.where(flag == side, side * element(self._u(inputs)) + _LEAVE_BIAS, _FREE)

        def leave(time, state, *inputs, **params):
            flags, last, zeno = state.discrete_state
            flags = jnp.reshape(flags, (-1,)).at[i].set(0).reshape(self._shape)
            return state.with_discrete_state(IntegratorState(flags, last, zeno))

        suffix = f"_{i}" if self._shape else ""
        self.declare_zero_crossing(enter_guard, enter, direction="positive_then_non_positive",
                                   name=f"reach_{name}{suffix}")
        self.declare_zero_crossing(leave_guard, leave, direction="positive_then_non_positive",
                                   name=f"leave_{name}{suffix}")

    # -- reset and Zeno events --------------------------------------------------------
    def _trigger_guard(self, time, state, *inputs, **params):
        return jnp.where(_truthy(self._input(inputs, "trigger")), 1.0, -1.0)


    def _reset(self, time, state, *inputs, **params):
        flags, last, zeno = state.discrete_state
        entering = ~zeno & (time - last < params["zeno_tolerance"])
        target = self._clip(self._reset_target(inputs, params), params)
        if self._reset_on_zeno:
            x = jnp.where(zeno, state.continuous_state, target)
        else:
            x = jnp.where(zeno | entering, state.continuous_state, target)
        if self._limits:
            flags = self._flags_at(x, self._u(inputs), params)
        return state.with_continuous_state(x).with_discrete_state(
            IntegratorState(flags, jnp.asarray(time, float), zeno | entering))

    def _release(self, time, state, *inputs, **params):
        """The trigger fell: integrate again from the held state and leave Zeno hold. The reset value is
        not read again: fed back from the state (a bouncing ball's -e v) it would undo the reset."""
        flags, last, zeno = state.discrete_state
        x = state.continuous_state
        if self._limits:
            flags = self._flags_at(x, self._u(inputs), params)
        return state.with_continuous_state(x).with_discrete_state(
            IntegratorState(flags, jnp.where(zeno, -jnp.inf, last), jnp.asarray(False)))


@block_info(
    category="dynamics",
    summary="Forward-Euler discrete integrator: x[k+1] = x[k] + dt u[k], y[k] = x[k].",
    description=(
        "Updates every dt from t0; after the update at t_k the output is x[k] (initial_state over the first "
        "period). A rising edge of 'reset_trigger' at t_k sets x[k] to the reset value; 'hold' keeps "
        "x[k+1] = x[k]; with limits every x[k] is clipped to [lower_limit, upper_limit]."
    ),
    parameters={"dt": ParamDoc("Sample period.", unit="s"), **_COMMON_DOCS},
    inputs=_PORTS,
    outputs=[PortDoc("out_0", "x[k], held over each sample period.", shape="shape of initial_state")],
    example="IntegratorDiscrete(dt=0.1, initial_state=0.0)",
    example_args={"dt": 0.1, "initial_state": 0.0},
)
class IntegratorDiscrete(_IntegratorBase):
    _keeps_initial_dtype = True

    def __init__(self, dt, initial_state, enable_reset=False, enable_hold=False, enable_limits=False,
                 lower_limit=None, upper_limit=None, enable_external_reset=False, dtype=None, **kwargs):
        super().__init__(**kwargs)
        dt = check_period(self, "dt", dt)
        self.declare_static_parameter("dt", dt)
        self._dt = dt
        self._declare_common(initial_state, enable_reset, enable_limits, lower_limit, upper_limit, enable_hold,
                             enable_external_reset)
        self._dtype = dtype
        x0 = self._dynamic_parameters["initial_state"]
        y0 = x0 if dtype is None else jnp.asarray(x0, dtype)
        # The previous trigger is kept only where an edge has to be detected.
        self._plain_state = "trigger" not in self._port
        self.declare_discrete_state(default_value=x0 if self._plain_state
                                    else DiscreteIntegratorState(x0, jnp.asarray(False)))
        # y[k] reads the reset inputs at the tick (a reset at t_k shows at once), never u or hold.
        reads = [self._port[k] for k in ("trigger", "value") if k in self._port]
        self.declare_output_port(self._output, period=dt, offset=0.0, default_value=y0,
                                 requires_inputs=reads or False)
        self.declare_periodic_update(self._update, period=dt, offset=0.0)

    def _current(self, state, inputs, params):
        """x[k] after a reset at t_k and the limits, and the trigger seen now."""
        if self._plain_state:
            return self._clip(state.discrete_state, params), jnp.asarray(False)
        x, last_trigger = state.discrete_state
        trigger = jnp.asarray(False)
        if "trigger" in self._port:
            trigger = _truthy(self._input(inputs, "trigger"))
            x = jnp.where(trigger & ~last_trigger, self._reset_target(inputs, params), x)
        return self._clip(x, params), trigger

    def _output(self, time, state, *inputs, **params):
        x, _ = self._current(state, inputs, params)
        return x if self._dtype is None else jnp.asarray(x, self._dtype)

    def _update(self, time, state, *inputs, **params):
        x, trigger = self._current(state, inputs, params)
        u = jnp.broadcast_to(jnp.asarray(inputs[self._port["u"]], float), self._shape)
        step = self._dt * u
        if "hold" in self._port:
            step = jnp.where(_truthy(self._input(inputs, "hold")), 0.0, step)
        x_next = self._clip(x + step, params).astype(jnp.result_type(x))
        return x_next if self._plain_state else DiscreteIntegratorState(x_next, trigger)
