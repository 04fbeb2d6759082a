"""`ModelicaFMUME`: a model-exchange FMU integrated by our own solvers.

The FMU's continuous states are the block's continuous state; its
derivatives, outputs and event indicators are host calls at a given
(t, x, u). Each event indicator is a zero crossing located by our event
search; the FMU's next time event is one more, on time; at either the reset
map runs the FMU's event iteration (`newDiscreteStates` /
`updateDiscreteStates` until it settles) and returns the new continuous
states.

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
from ..framework.metadata import ParamDoc, block_info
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
        "the FMU's inputs and outputs in modelDescription order. FMU parameters are set at construction "
        "(`parameters=`) and are static block parameters. Not differentiable."),
    parameters={
        "file_name": ParamDoc("Path of the .fmu file."),
        "input_names": ParamDoc("FMU inputs to expose as ports, in this order (default: all)."),
        "output_names": ParamDoc("FMU outputs to expose as ports, in this order (default: all)."),
        "parameters": ParamDoc("Start values of FMU parameters, by variable name ('.' may be written '_')."),
        "start_time": ParamDoc("The time the FMU is initialised at (the run's start).", unit="s"),
    },
    differentiable=False,
    mcp=False,
    example_args={"file_name": "BouncingBall.fmu"},
)
class ModelicaFMUME(FmuBlockMixin, LeafSystem):
    """A model-exchange FMU as a block (see the module docstring)."""

    def __init__(self, file_name: str, name: str | None = None, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None, parameters: dict | None = None,
                 start_time: float = 0.0, **kwargs):
        super().__init__(name=name, **kwargs)
        self._open(file_name, "ModelExchange", input_names, output_names, parameters, static=True)
        md = self.model_description
        if not self._host.archive.interface.canGetAndSetFMUstate:
            self._host.close()
            raise BlockInitializationError(
                f"{self._owner}: the FMU cannot get and set its state (canGetAndSetFMUstate is false), which "
                "model exchange here needs to re-evaluate it at rejected steps; use its co-simulation with "
                "ModelicaFMU instead")
        self.declare_static_parameters(file_name=str(file_name), start_time=float(start_time))
        self._nx = len(md.derivatives)
        self._nz = int(md.numberOfEventIndicators or len(getattr(md, "eventIndicators", []) or []))
        self._t_start = float(start_time)
        self._snapshots: dict[int, Any] = {}
        self._current = -1
        x0, t_next = self._initialize()
        self.declare_discrete_state(default_value={"n": np.int64(0), "t_next": np.float64(t_next)})
        if self._nx:
            self.declare_continuous_state(default_value=jnp.asarray(x0), ode=self._ode)
        names = [v.name for v in self.fmu_input_vars]
        deps = {u.variable.name: u.dependencies for u in md.outputs}
        for i, v in enumerate(self.fmu_output_vars):
            d = deps.get(v.name)
            ft = list(range(len(names))) if d is None else [names.index(x.name) for x in d if x.name in names]
            self.declare_output_port(_output(self, i), name=v.name, requires_inputs=ft)
        for i in range(self._nz):
            self.declare_zero_crossing(_indicator(self, i), self._event, direction="crosses_zero",
                                       name=f"event_indicator_{i}")
        self.declare_zero_crossing(self._time_guard, self._event, direction="negative_then_non_negative",
                                   name="time_event")

    # -- host side ------------------------------------------------------------------
    def _initialize(self):
        host = self._host
        host.instantiate()
        self._set_parameters(self._static_values)
        host.enter_initialization(self._t_start)
        host.exit_initialization()
        t_next = self._settle()
        host.call("enterContinuousTimeMode")
        x0 = self._get_x()
        self._store(0)
        return x0, t_next

    def _settle(self) -> float:
        """Event iteration until the FMU needs no more; the next time event (or none)."""
        method = "newDiscreteStates" if self.version == "2.0" else "updateDiscreteStates"
        for _ in range(1000):
            needed, terminate, _nom, _vals, defined, t_next = self._host.call(method)
            if terminate:
                raise BlockRuntimeError(f"{self._owner}: the FMU asked to terminate the simulation"
                                        f"{self._host.log_text()}")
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

    def _at(self, t, x, u, n) -> None:
        self._restore(int(n))
        host = self._host
        host.call("setTime", float(t))
        if self._nx:
            xs = np.ascontiguousarray(x, dtype=np.float64)
            host.call("setContinuousStates", xs.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self._nx)
        if self.fmu_input_vars:
            host.set(self._in_group, u)

    def _host_derivatives(self, t, x, u, n):
        self._at(t, x, u, n)
        dx = np.zeros(self._nx)
        method = "getDerivatives" if self.version == "2.0" else "getContinuousStateDerivatives"
        self._host.call(method, dx.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self._nx)
        return dx

    def _host_indicators(self, t, x, u, n):
        self._at(t, x, u, n)
        z = np.zeros(self._nz)
        self._host.call("getEventIndicators", z.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self._nz)
        return z

    def _host_outputs(self, t, x, u, n):
        self._at(t, x, u, n)
        return tuple(self._host.get(self._out_group))

    def _host_event(self, t, x, u, n):
        n = int(n)
        self._at(t, x, u, n)
        host = self._host
        host.call("enterEventMode")
        t_next = self._settle()
        host.call("enterContinuousTimeMode")
        x_new = self._get_x()
        self._store(n + 1)
        return x_new, np.int64(n + 1), np.float64(t_next)

    # -- traced side ----------------------------------------------------------------
    def _args(self, time, state, inputs):
        x = state.continuous_state if self._nx else jnp.zeros((0,))
        return (jnp.asarray(time, jnp.float64), x, tuple(jnp.asarray(u) for u in inputs), state.discrete_state["n"])

    def _ode(self, time, state, *inputs, **params):
        shape = jax.ShapeDtypeStruct((self._nx,), jnp.float64)
        return host_call(weak_method(self._host_derivatives), shape, self._owner, *self._args(time, state, inputs),
                         pure=True)

    def _indicators(self, time, state, inputs):
        shape = jax.ShapeDtypeStruct((self._nz,), jnp.float64)
        return host_call(weak_method(self._host_indicators), shape, self._owner, *self._args(time, state, inputs),
                         pure=True)

    def _outputs(self, time, state, inputs):
        shapes = tuple(jax.ShapeDtypeStruct(v.shape, v.dtype) for v in self.fmu_output_vars)
        return host_call(weak_method(self._host_outputs), shapes, self._owner, *self._args(time, state, inputs),
                         pure=True)

    def _time_guard(self, time, state, *inputs, **params):
        return time - state.discrete_state["t_next"]

    def _event(self, time, state, *inputs, **params):
        shapes = (jax.ShapeDtypeStruct((self._nx,), jnp.float64), jax.ShapeDtypeStruct((), jnp.int64),
                  jax.ShapeDtypeStruct((), jnp.float64))
        x, n, t_next = host_call(weak_method(self._host_event), shapes, self._owner,
                                 *self._args(time, state, inputs))
        new = state.with_discrete_state({"n": n, "t_next": t_next})
        return new.with_continuous_state(x) if self._nx else new


def _output(block: ModelicaFMUME, i: int):
    def callback(time, state, *inputs, **params):
        return block._outputs(time, state, inputs)[i]

    return callback


def _indicator(block: ModelicaFMUME, i: int):
    def guard(time, state, *inputs, **params):
        return block._indicators(time, state, inputs)[i]

    return guard
