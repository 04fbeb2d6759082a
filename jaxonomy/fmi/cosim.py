"""`ModelicaFMU`: an FMI 2.0 / 3.0 co-simulation FMU as a block.

The block steps its FMU at the communication step `dt` from one periodic
update (a host call through `jax.pure_callback`). At the tick at time t_k:

1. tick 0 (the run's start t0): the FMU is (re)instantiated, its parameters
   set from the context, the inputs u(t0) set in initialisation mode, and
   initialisation finished; y(t0) is read;
2. later ticks: `doStep(t_{k-1}, dt)` with the inputs set at the previous tick,
   then y(t_k) is read, then the inputs u(t_k) are set for the next step.

So the outputs over [t_k, t_{k+1}) are the FMU's outputs at t_k, the same
sequence of FMI calls as `fmpy.simulate_fmu` with `output_interval=dt` (no lag
of one sample). With `first_step_at_zero=True` the step is taken at the tick
instead: the outputs over [t_k, t_{k+1}) are those at t_{k+1} (computed from
u(t_k)).

The outputs are discrete state, so they never feed through within an
instant: an FMU in a feedback loop needs no extra delay.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import BlockInitializationError, BlockRuntimeError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from .host_call import host_call, weak_method
from .variables import FmuBlockMixin

__all__ = ["ModelicaFMU"]


@block_info(
    category="fmi",
    summary="An FMI 2.0/3.0 co-simulation FMU, stepped at its communication step dt.",
    description=(
        "Ports are the FMU's inputs and outputs in modelDescription order, named after the variables. "
        "FMU parameters are block parameters (set before initialisation at the start of every run). "
        "Not differentiable. Over MCP the file is read from the "
        "server's data directories, and describe_block(block_type='NAME.fmu') lists that FMU's variables."),
    parameters={
        "file_name": ParamDoc("Path of the .fmu file (over MCP: in the server's data directories).", type="str"),
        "dt": ParamDoc("Communication step.", unit="s", type="float"),
        "input_names": ParamDoc("FMU inputs to expose as ports, in this order (default: all).", type="list"),
        "output_names": ParamDoc("FMU outputs to expose as ports, in this order (default: all).", type="list"),
        "parameters": ParamDoc("Start values of FMU parameters, by variable name ('.' may be written '_').",
                               type="dict"),
        "start_time": ParamDoc("The FMU's clock at the start of a run.", unit="s"),
        "first_step_at_zero": ParamDoc("Step at each tick and hold the result (outputs lead by one step)."),
    },
    differentiable=False,
    inputs=[PortDoc("{name}", "An FMU input variable (named as in the FMU; describe_block with the .fmu path "
                                "lists them).")],
    outputs=[PortDoc("{name}", "An FMU output variable (named as in the FMU).")],
    example="ModelicaFMU('VanDerPol.fmu', 0.01)",
    example_args={"file_name": "VanDerPol.fmu", "dt": 0.01},
)
class ModelicaFMU(FmuBlockMixin, LeafSystem):
    """A co-simulation FMU as a block (see the module docstring for the timing).

    Attributes: `fmu_input_vars`, `fmu_output_vars` (`FmuVariable`s in port
    order), `fmu_parameter_vars` (by block parameter name), `model_description`
    (fmpy's), `fmu_log` (the FMU's recent log messages)."""

    def __init__(self, file_name: str, dt: float, name: str | None = None, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None, parameters: dict | None = None, start_time: float = 0.0,
                 first_step_at_zero: bool = False, **kwargs):
        super().__init__(name=name, **kwargs)
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise BlockInitializationError(f"ModelicaFMU '{self.name}': dt={dt!r} must be a positive number of seconds")
        self._dt, self._start_time, self._lead = dt, float(start_time), bool(first_step_at_zero)
        self._open(file_name, "CoSimulation", input_names, output_names, parameters)
        self.declare_static_parameters(file_name=str(file_name), dt=dt, start_time=float(start_time),
                                       first_step_at_zero=bool(first_step_at_zero))
        y0 = tuple(jnp.asarray(_start_or_zero(v)) for v in self.fmu_output_vars)
        self.declare_discrete_state(default_value={"k": np.int64(0), "t0": np.float64(0.0), "y": y0})
        for i, v in enumerate(self.fmu_output_vars):
            self.declare_output_port(_reader(i), name=v.name, requires_inputs=False)
        self.declare_periodic_update(self._tick, period=dt, offset=0.0)
        experiment = self.model_description.defaultExperiment
        # The FMU's own default tolerance for its internal solver (what fmpy passes too).
        self._tolerance = (float(experiment.tolerance) if experiment is not None and experiment.tolerance
                           is not None else None)
        self._k = 0  # host side: ticks done in the current run
        self._t = 0.0  # host side: the FMU's current time
        self._steps = 0
        self._last_y: list = []

    # -- the periodic update ----------------------------------------------------
    def _tick(self, time, state, *inputs, **params):
        xd = state.discrete_state
        k = xd["k"]
        expected = xd["t0"] + k.astype(jnp.float64) * self._dt
        due = jnp.abs(time - expected) <= 1e-9 * jnp.maximum(1.0, jnp.abs(time))
        shapes = tuple(jax.ShapeDtypeStruct(v.shape, v.dtype) for v in self.fmu_output_vars)
        u = tuple(jnp.asarray(x) for x in inputs)
        p = tuple(jnp.asarray(params[n]) for n in self.fmu_parameter_vars)
        owner = self._owner

        def first(_):
            return host_call(weak_method(self._host_init), shapes, owner, jnp.asarray(time, jnp.float64), u, p)

        def step(_):
            return host_call(weak_method(self._host_step), shapes, owner, k, jnp.asarray(time, jnp.float64), u)

        def keep(_):
            return tuple(xd["y"])

        branch = jnp.where(k == 0, 0, jnp.where(due, 1, 2))
        y = jax.lax.switch(branch, (first, step, keep), None)
        fired = branch < 2
        return {"k": jnp.where(fired, k + 1, k), "t0": jnp.where(k == 0, time, xd["t0"]), "y": tuple(y)}

    def _host_init(self, t, u, p):
        host, t = self._host, float(t)
        self._steps = 0
        self._t = self._start_time
        host.instantiate()
        self._set_parameters(p)
        host.enter_initialization(self._t, self._tolerance)
        host.set(self._in_group, u)
        host.exit_initialization()
        if self.version == "3.0":
            pass  # FMI 3 co-simulation enters step mode when initialisation ends (event mode unused)
        if self._lead:
            self._do_step()
        self._last_y = host.get(self._out_group)
        self._k = 1
        return tuple(self._last_y)

    def _host_step(self, k, t, u):
        k = int(k)
        if k == self._k - 1:  # the same tick evaluated again: the FMU has moved on already
            return tuple(self._last_y)
        if k != self._k:
            raise BlockRuntimeError(
                f"{self._owner}: the run asked for communication step {k} but the FMU is at step {self._k}; an "
                "FMU keeps hidden state, so a run cannot resume from an older context; start from a new context")
        host = self._host
        if self._lead:
            host.set(self._in_group, u)
            self._do_step()
            self._last_y = host.get(self._out_group)
        else:
            self._do_step()
            self._last_y = host.get(self._out_group)
            host.set(self._in_group, u)
        self._k = k + 1
        return tuple(self._last_y)

    def _do_step(self) -> None:
        # The FMU's time as fmpy counts it: start + n * dt (no drift from repeated sums), and the step the
        # difference of two such points (not dt itself: an FMU's internal steps can depend on the last bit).
        h = (self._start_time + (self._steps + 1) * self._dt) - self._t
        if self.version == "2.0":
            self._host.do_step_fmi2(self._t, h)
        else:
            res = self._host.call("doStep", currentCommunicationPoint=self._t, communicationStepSize=h)
            if res is not None and res[1]:
                raise BlockRuntimeError(f"{self._owner}: the FMU asked to terminate the simulation at "
                                        f"t={self._t + self._dt:g}{self._host.log_text()}")
        self._steps += 1
        self._t = self._start_time + self._steps * self._dt


def _reader(i: int):
    return lambda time, state, *inputs, **params: state.discrete_state["y"][i]


def _start_or_zero(v) -> np.ndarray:
    if v.start is not None:
        return np.asarray(v.start, dtype=v.dtype)
    return np.zeros(v.shape, dtype=v.dtype)
