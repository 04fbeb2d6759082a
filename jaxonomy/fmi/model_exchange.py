"""`ModelicaFMUME`: a model-exchange FMU integrated by our own solvers.

The FMU's continuous states are the block's continuous state; its
derivatives, outputs and event indicators are host calls at a given
(t, x, u). Each event indicator is a zero crossing located by our event
search; the FMU's next time event is one more, on time; step events are a
third (below); at any of them the reset map runs the FMU's event iteration
(`newDiscreteStates` / `updateDiscreteStates` until it settles) and returns
the new continuous states.

Step events: an FMU that needs `completedIntegratorStep` (FMI 2: unless
`completedIntegratorStepNotNeeded`; FMI 3: `needsCompletedIntegratorStep`)
gets one more guard, the FMU's answer to `completedIntegratorStep` at
(t, x) as a level (1 for event mode, plus 2 to terminate), declared as a
step-end guard (`declare_zero_crossing(..., at_step_end=True)`,
`jaxonomy/simulation/step_end.py`): as FMI prescribes, it is asked once
after each accepted step, at the step's end, never at the points inside a
step or during an event search, and when the FMU asks for event mode the
event iteration runs at that step's end, with no location (a terminate
request ends the run there). The loop also asks at event points (which end
a step cut short) and after events; each call is made with the FMU restored
to the right event count. With event indicators, the answer comes back in
the indicators' host call at a step's end (one call for both); inside a step
and during the search the indicators are read alone.

The FMU's discrete state (its modes, counters) lives in the FMU. So that
every evaluation sees the right one, the block counts events in its
discrete state (`n`) and keeps the FMU state after each event
(`getFMUstate`): a call made with count n first restores snapshot n when the
FMU is elsewhere. Evaluations are then pure functions of (t, x, u, n), as
our solvers and event search assume (they probe, reject and retry steps);
this needs an FMU with `canGetAndSetFMUstate` (every Reference FMU has it).
"""

from __future__ import annotations

import ctypes
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import BlockInitializationError, BlockRuntimeError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from .host_call import host_call, weak_method
from .variables import FmuBlockMixin

__all__ = ["ModelicaFMUME"]

_NO_EVENT = 1e300  # "no time event": a guard t - 1e300 never reaches zero


@block_info(
    category="fmi",
    summary="An FMI 2.0/3.0 model-exchange FMU, integrated by our solvers with our event search.",
    description=(
        "Continuous states and derivatives come from the FMU; its event indicators are zero crossings and its "
        "time events are events on time; at each the FMU's event iteration runs until it settles. Ports are "
        "the FMU's inputs and outputs in modelDescription order. FMU parameters are block parameters "
        "(`parameters=` gives their defaults): a new value in the context re-initialises the FMU at the next run, "
        "unless it moves the FMU's initial states. Not differentiable. Over MCP the file is read from the "
        "server's data directories, and describe_block(block_type='NAME.fmu') lists that FMU's variables."),
    parameters={
        "file_name": ParamDoc("Path of the .fmu file (over MCP: in the server's data directories).", type="str"),
        "input_names": ParamDoc("FMU inputs to expose as ports, in this order (default: all).", type="list"),
        "output_names": ParamDoc("FMU outputs to expose as ports, in this order (default: all).", type="list"),
        "parameters": ParamDoc("Start values of FMU parameters, by variable name ('.' may be written '_').",
                               type="dict"),
        "start_time": ParamDoc("The time the FMU is initialised at (the run's start).", unit="s"),
        "step_events": ParamDoc("Ask the FMU completedIntegratorStep and honour its step events (default: "
                                "when its model description says it needs the call).", type="bool"),
    },
    differentiable=False,
    inputs=[PortDoc("{name}", "An FMU input variable (named as in the FMU; describe_block with the .fmu path "
                                "lists them).")],
    outputs=[PortDoc("{name}", "An FMU output variable (named as in the FMU).")],
    example="ModelicaFMUME('BouncingBall.fmu')",
    example_args={"file_name": "BouncingBall.fmu"},
)
class ModelicaFMUME(FmuBlockMixin, LeafSystem):
    """A model-exchange FMU as a block (see the module docstring)."""

    def __init__(self, file_name: str, name: str | None = None, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None, parameters: dict | None = None,
                 start_time: float = 0.0, step_events: bool | None = None, **kwargs):
        super().__init__(name=name, **kwargs)
        self._open(file_name, "ModelExchange", input_names, output_names, parameters)
        md = self.model_description
        if not self._host.archive.interface.canGetAndSetFMUstate:
            self._host.close()
            raise BlockInitializationError(
                f"{self._owner}: the FMU cannot get and set its state (canGetAndSetFMUstate is false), which "
                "model exchange here needs to re-evaluate it at rejected steps; use its co-simulation with "
                "ModelicaFMU instead")
        needs_step = bool(getattr(md.modelExchange, "needsCompletedIntegratorStep", True))
        self._step_events = needs_step if step_events is None else bool(step_events)
        self._nz = int(md.numberOfEventIndicators or len(getattr(md, "eventIndicators", []) or []))
        self._fold = bool(self._step_events and self._nz)  # at step ends the level rides on the indicators' call
        self._guard_memo = None
        self.declare_static_parameters(file_name=str(file_name), start_time=float(start_time),
                                       step_events=self._step_events)
        # FMI 3 derivatives may be arrays (StateSpace's der(x) has n elements).
        self._nx = sum(self._variables[d.variable.name].size if d.variable.name in self._variables else 1
                       for d in md.derivatives)
        self._t_start = float(start_time)
        self._fmi_names = tuple(f"fmi{self.version[0]}{name}" for name in (
            "SetTime", "SetContinuousStates",
            "GetDerivatives" if self.version == "2.0" else "GetContinuousStateDerivatives", "GetEventIndicators"))
        self._x_buffer, self._dx_buffer, self._z_buffer = np.zeros(self._nx), np.zeros(self._nx), np.zeros(self._nz)
        self._x_pointer, self._dx_pointer, self._z_pointer = (
            b.ctypes.data_as(ctypes.POINTER(ctypes.c_double)) for b in (self._x_buffer, self._dx_buffer, self._z_buffer))
        self._snapshots: dict[int, Any] = {}
        self._terminate = False
        self._stopped: dict[int, bool] = {}
        self._current = -1
        self._p_now = tuple(self._parameter_defaults)
        x0, t_next = self._initialize()
        self._x0, self._t_next0 = x0, t_next
        if self._terminate:
            self._host.close()
            raise BlockInitializationError(f"{self._owner}: the FMU asked to terminate during initialisation"
                                           f"{self._host.log_text()}")
        self.declare_discrete_state(default_value={"n": np.int64(0), "t_next": np.float64(t_next),
                                                   "stop": np.float64(0.0)})
        if self._nx:
            self.declare_continuous_state(default_value=jnp.asarray(x0), ode=self._ode)
        names = [v.name for v in self.fmu_input_vars]
        deps = {u.variable.name: u.dependencies for u in md.outputs}
        self._output_feedthrough = []
        for i, v in enumerate(self.fmu_output_vars):
            d = deps.get(v.name)
            ft = list(range(len(names))) if d is None else [names.index(x.name) for x in d if x.name in names]
            self._output_feedthrough.append(ft)
            self.declare_output_port(_output(self, i), name=v.name, requires_inputs=ft)
        self._output_calls = [self._host_output(i) for i in range(len(self.fmu_output_vars))]
        self._continuous_groups: dict = {}
        self._no_inputs = self._host.group([])
        # A change of a discrete input is an event: the FMU takes discrete inputs in event mode only.
        discrete = False
        for k, v in enumerate(self.fmu_input_vars):
            if v.variability == "discrete":
                discrete = True
                self.declare_zero_crossing(_input_level(k, v.size), self._event, direction="edge_detection",
                                           name=f"input_change_{v.name}")
        if discrete:
            # ... and their values at the start reach it in an event at the start time (a one-shot update).
            self.declare_periodic_update(self._start_event, period=float("inf"), offset=float(start_time))
        for i in range(self._nz):
            self.declare_zero_crossing(_indicator(self, i), self._event, direction="crosses_zero",
                                       name=f"event_indicator_{i}")
        self.declare_zero_crossing(self._time_guard, self._event, direction="negative_then_non_negative",
                                   name="time_event")
        if self._step_events:
            self.declare_zero_crossing(self._step_guard, self._event, direction="edge_detection", name="step_event",
                                       at_step_end=True)
        # An event at which the FMU asks to terminate sets `stop`, which ends the run there.
        self.declare_zero_crossing(lambda time, state, *u, **p: state.discrete_state["stop"], None,
                                   direction="edge_detection", terminal=True, name="terminate")

    # -- host side ------------------------------------------------------------------
    def _initialize(self):
        """(Re-)initialise the FMU with the parameters `_p_now`: snapshot 0 is the state after it."""
        host = self._host
        if host.live:  # after a failed call the instance, and its snapshots, are gone already
            for snapshot in self._snapshots.values():  # those of other parameter values
                host.call("freeFMUstate" if self.version == "2.0" else "freeFMUState", snapshot)
        self._snapshots.clear()
        self._stopped.clear()
        self._p_seen = self._event_memo = None
        self._current = -1
        self._terminate = False
        host.instantiate()
        self._set_parameters(self._p_now)
        host.enter_initialization(self._t_start)
        host.exit_initialization()
        t_next = self._settle()
        host.call("enterContinuousTimeMode")
        x0 = self._get_x()
        self._store(0)
        return x0, t_next

    def _ensure_parameters(self, p) -> None:
        """The context's FMU parameters p, when they differ from the ones the FMU runs with, re-initialise it
        (so they change between runs, as for `ModelicaFMU`). The context's initial continuous states and
        first time event come from construction: parameters that move either are refused."""
        # Every host call checks; the bytes of the values last found equal make that cheap.
        seen = tuple(np.asarray(a).tobytes() for a in p)
        if seen == self._p_seen and self._host.live:
            return
        if all(np.array_equal(a, b) for a, b in zip(p, self._p_now)):
            if not self._host.live:  # a failed FMI call freed the instance: start again from initialisation
                self._initialize()
            self._p_seen = seen
            return
        changed = [k for k, a, b in zip(self.fmu_parameter_vars, p, self._p_now) if not np.array_equal(a, b)]
        before = self._p_now
        self._p_now = tuple(np.array(a, dtype=v.dtype).reshape(v.shape)
                            for a, v in zip(p, self.fmu_parameter_vars.values()))
        x0, t_next = self._initialize()
        if self._terminate or not np.array_equal(x0, self._x0) or t_next != self._t_next0:
            terminated = self._terminate
            self._p_now = before  # back to values the context fits, so a later run with them works
            self._initialize()
            if terminated:
                raise BlockRuntimeError(f"{self._owner}: with parameters {changed} changed the FMU asked to "
                                        f"terminate during initialisation{self._host.log_text()}")
            what = (f"its initial continuous states ({self._x0.tolist()} -> {x0.tolist()})"
                    if not np.array_equal(x0, self._x0) else f"its first time event ({self._t_next0} -> {t_next})")
            raise BlockRuntimeError(
                f"{self._owner}: changing parameters {changed} changes {what}, which the context fixed when the "
                f"block was made; construct the block with parameters={{...}} set to the new values instead")

    def _settle(self) -> float:
        """Event iteration until the FMU needs no more; the next time event (or none)."""
        method = "newDiscreteStates" if self.version == "2.0" else "updateDiscreteStates"
        for _ in range(1000):
            needed, terminate, _nom, _vals, defined, t_next = self._host.call(method)
            if terminate:
                self._terminate = True
                return _NO_EVENT
            if not needed:
                return float(t_next) if defined else _NO_EVENT
        raise BlockRuntimeError(f"{self._owner}: the FMU's event iteration did not settle in 1000 rounds"
                                f"{self._host.log_text()}")

    def _get_x(self) -> np.ndarray:
        x = np.zeros(self._nx)
        if self._nx:
            self._host.call("getContinuousStates", x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self._nx)
        return x

    def _store(self, n: int) -> None:
        get, free = (("getFMUstate", "freeFMUstate") if self.version == "2.0" else ("getFMUState", "freeFMUState"))
        old = self._snapshots.get(n)
        if old is not None:
            self._host.call(free, old)
        self._snapshots[n] = self._host.call(get)
        self._current = n

    def _restore(self, n: int) -> None:
        if n == self._current:
            return
        if n not in self._snapshots:
            raise BlockRuntimeError(f"{self._owner}: the run asked for the FMU's state after event {n}, which "
                                    "was never reached; start from a new context")
        self._host.call("setFMUstate" if self.version == "2.0" else "setFMUState", self._snapshots[n])
        self._current = n

    def _at(self, t, x, u, n, p, group=None, event: bool = False) -> None:
        """Bring the FMU to parameters p (re-initialising it when they changed) and
        event count n, and set t, x and the inputs in `group` (default all). Outside
        event mode only continuous inputs may be set; a discrete input reaches the
        FMU at the event its change fires."""
        self._ensure_parameters(p)
        self._restore(int(n))
        host = self._host
        # The FMI functions themselves, not fmpy's wrappers (a few us each, and the loop sets t and x
        # for every derivative evaluation), into buffers made once.
        self._fmi_call(0, float(t))
        if self._nx:
            self._x_buffer[:] = x
            self._fmi_call(1, self._x_pointer, self._nx)
        group = self._in_group if group is None else group
        if not event:
            cached = self._continuous_groups.get(id(group))
            if cached is None:  # the continuous inputs of `group`, made once
                keep = [i for i, v in enumerate(group.variables) if v.variability != "discrete"]
                sub = group if len(keep) == len(group.variables) else host.group([group.variables[i] for i in keep])
                cached = self._continuous_groups[id(group)] = (group, sub, keep)
            _, sub, keep = cached
            if sub is not group:
                group, u = sub, [u[i] for i in keep]
        if group.variables:
            host.set(group, u)

    def _fmi_call(self, which: int, *args) -> None:
        """FMI function `self._fmi_names[which]` (set time, set states, get derivatives, get event
        indicators) on the instance, called directly; a status above warning fails the run."""
        host = self._host
        status = host.fmu._functions[self._fmi_names[which]](host.fmu.component, *args)
        if status > 1:
            host._failed(self._fmi_names[which], status)

    def _host_derivatives(self, t, x, u, n, p):
        self._at(t, x, u, n, p)
        self._fmi_call(2, self._dx_pointer, self._nx)
        return self._dx_buffer.copy()

    def _host_indicators(self, t, x, u, n, p):
        """The event indicators at (t, x)."""
        self._at(t, x, u, n, p)
        self._fmi_call(3, self._z_pointer, self._nz)
        return self._z_buffer.copy()

    def _host_indicators_and_step(self, t, x, u, n, p):
        """The event indicators at (t, x), then the step-event level (at a step's end)."""
        z = np.zeros(self._nz + 1)
        z[:-1] = self._host_indicators(t, x, u, n, p)
        z[-1] = self._step_level()
        return z

    def _host_step_request(self, t, x, u, n, p):
        self._at(t, x, u, n, p)
        return self._step_level()

    def _step_level(self) -> np.float64:
        """The FMU's `completedIntegratorStep` answer at the (t, x) just set, as a level: 1 for
        enterEventMode, plus 2 for terminateSimulation (see the module docstring)."""
        enter, terminate = self._host.call("completedIntegratorStep", False)
        return np.float64((1.0 if enter else 0.0) + (2.0 if terminate else 0.0))

    def _host_output(self, i: int):
        """Output i alone, setting only the inputs it depends on (the others come as None)."""
        group = self._host.group([self.fmu_output_vars[i]])
        inputs = self._host.group([self.fmu_input_vars[k] for k in self._output_feedthrough[i]])

        def call(t, x, u, n, p):
            self._at(t, x, u, n, p, inputs)
            return self._host.get(group)[0]

        return call

    def _host_event(self, t, x, u, n, p):
        # Several events of the block share this reset map, and the engine evaluates each (then selects):
        # the same event point gets one event iteration.
        key = (float(t), np.asarray(x).tobytes(), int(n), tuple(np.asarray(a).tobytes() for a in (*u, *p)))
        if self._event_memo is not None and self._event_memo[0] == key:
            return self._event_memo[1]
        out = self._host_event_at(t, x, u, n, p)
        self._event_memo = (key, out)
        return out

    def _host_event_at(self, t, x, u, n, p):
        n = int(n)
        if self._stopped.get(n):  # another event of the same instant, after the FMU asked to stop
            return np.asarray(x, np.float64), np.int64(n), np.float64(_NO_EVENT), np.float64(1.0)
        self._at(t, x, u, n, p, group=self._no_inputs)
        host = self._host
        # The event point ends an accepted step: the call an integrator makes there (and its terminate request).
        step_stop = bool(self._step_events and host.call("completedIntegratorStep", False)[1])
        host.call("enterEventMode")
        if self.fmu_input_vars:
            host.set(self._in_group, u)
        self._terminate = False
        t_next = self._settle()
        stop = self._terminate or step_stop
        # Back to continuous time even when it asked to stop: the run still reads outputs there.
        host.call("enterContinuousTimeMode")
        x_new = self._get_x()
        self._store(n + 1)
        self._stopped[n + 1] = stop
        return x_new, np.int64(n + 1), np.float64(t_next), np.float64(1.0 if stop else 0.0)

    # -- traced side ----------------------------------------------------------------
    def _args(self, time, state, inputs, params):
        x = state.continuous_state if self._nx else jnp.zeros((0,))
        p = tuple(jnp.asarray(params[k]) for k in self.fmu_parameter_vars)
        return (jnp.asarray(time, jnp.float64), x, tuple(jnp.asarray(u) for u in inputs), state.discrete_state["n"], p)

    def _ode(self, time, state, *inputs, **params):
        shape = jax.ShapeDtypeStruct((self._nx,), jnp.float64)
        return host_call(weak_method(self._host_derivatives), shape, self._owner,
                         *self._args(time, state, inputs, params), pure=True)

    def _indicators(self, time, state, inputs, params, with_step: bool = False):
        """The FMU's event indicators at one point, from one host call; `with_step` adds the step-event
        level after them. The engine evaluates each guard on its own, with the same traced arguments: the
        call made for the first is kept (by the identity of those tracers, which belong to one trace) and
        read by the others at that point. Where every guard is read (a step's end) the engine traces the
        step-end guard first (`step_end.GuardSets.every`), so its call, with the level, serves the
        indicators too; inside a step only the indicators are asked for."""
        key = (time, state, *inputs, *(params[k] for k in self.fmu_parameter_vars))
        memo = self._guard_memo
        if (memo is not None and isinstance(time, jax.core.Tracer) and len(memo[0]) == len(key)
                and all(a is b for a, b in zip(memo[0], key)) and (memo[2] or not with_step)):
            return memo[1]
        fn = self._host_indicators_and_step if with_step else self._host_indicators
        shape = jax.ShapeDtypeStruct((self._nz + int(with_step),), jnp.float64)
        values = host_call(weak_method(fn), shape, self._owner, *self._args(time, state, inputs, params), pure=True)
        self._guard_memo = (key, values, with_step) if isinstance(time, jax.core.Tracer) else None
        return values

    def _output_value(self, i, time, state, inputs, params):
        v = self.fmu_output_vars[i]
        given = [inputs[k] for k in self._output_feedthrough[i]]
        return host_call(_weak_item(self, "_output_calls", i), jax.ShapeDtypeStruct(v.shape, v.dtype), self._owner,
                         *self._args(time, state, given, params), pure=True)

    def _start_event(self, time, state, *inputs, **params):
        """The event at the start time that hands the FMU its discrete inputs (their start values are
        unknown at construction). A continuous-state jump it causes is not applied (updates at a sample
        time set discrete state only); the FMU's own state is the one after the event."""
        shapes = (jax.ShapeDtypeStruct((self._nx,), jnp.float64), jax.ShapeDtypeStruct((), jnp.int64),
                  jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((), jnp.float64))
        _x, n, t_next, stop = host_call(weak_method(self._host_event), shapes, self._owner,
                                        *self._args(time, state, inputs, params))
        return {"n": n, "t_next": t_next, "stop": stop}

    def _step_guard(self, time, state, *inputs, **params):
        if self._fold:  # after the indicators, in their call
            return self._indicators(time, state, inputs, params, with_step=True)[self._nz]
        shape = jax.ShapeDtypeStruct((), jnp.float64)
        return host_call(weak_method(self._host_step_request), shape, self._owner,
                         *self._args(time, state, inputs, params), pure=True)

    def _time_guard(self, time, state, *inputs, **params):
        return time - state.discrete_state["t_next"]

    def _event(self, time, state, *inputs, **params):
        shapes = (jax.ShapeDtypeStruct((self._nx,), jnp.float64), jax.ShapeDtypeStruct((), jnp.int64),
                  jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((), jnp.float64))
        x, n, t_next, stop = host_call(weak_method(self._host_event), shapes, self._owner,
                                       *self._args(time, state, inputs, params))
        new = state.with_discrete_state({"n": n, "t_next": t_next, "stop": stop})
        return new.with_continuous_state(x) if self._nx else new


def _output(block: ModelicaFMUME, i: int):
    def callback(time, state, *inputs, **params):
        return block._output_value(i, time, state, inputs, params)

    return callback


def _weak_item(block, attr: str, i: int):
    """`getattr(block, attr)[i]` through a weak reference to the block (see `weak_method`)."""
    import weakref

    ref = weakref.ref(block)

    def call(*args):
        b = ref()
        if b is None:
            raise BlockRuntimeError("an FMU block was garbage-collected while a compiled program still used it")
        return getattr(b, attr)[i](*args)

    return call


def _input_level(k: int, size: int):
    weights = jnp.arange(1.0, size + 1.0)

    def guard(time, state, *inputs, **params):
        return jnp.sum(jnp.reshape(jnp.asarray(inputs[k], jnp.float64), (-1,)) * weights)

    return guard


def _indicator(block: ModelicaFMUME, i: int):
    def guard(time, state, *inputs, **params):
        return block._indicators(time, state, inputs, params)[i]

    return guard
