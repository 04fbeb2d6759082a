"""The co-simulation slave inside an FMU written by `build_fmu`.

`JaxonomyDiagramSlave` is a `pythonfmu.Fmi2Slave`: pythonfmu's native
wrapper (shipped in the FMU) starts, or joins, a Python interpreter and
calls it. At instantiation it unpickles the diagram from the FMU's
resources; each `doStep(t, h)` fixes the exported inputs at their current
values and runs `simulate` over [t, t + h] from the last context, counting
periodic ticks from the start time, so a run in steps keeps the diagram's
own sample times. The compiled program is reused from step to step.
"""

from __future__ import annotations

import os
import pickle
from typing import Any

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

__all__ = ["JaxonomyDiagramSlave", "SPEC_FILE"]

SPEC_FILE = "jaxonomy_diagram.pkl"


class JaxonomyDiagramSlave(Fmi2Slave):
    """Runs a pickled diagram spec (see `jaxonomy.fmi.export`) as an FMI 2.0 slave."""

    description = "A Jaxonomy diagram exported with jaxonomy.fmi.build_fmu"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, SPEC_FILE), "rb") as f:
            spec = pickle.load(f)
        self.spec = spec
        self.description = spec.get("description") or self.description
        self._u = {name: float(start) for name, start in spec["inputs"]}
        self._y = {name: 0.0 for name in spec["outputs"]}
        self._p = {name: float(value) for name, value in spec["parameters"]}
        for name in self._u:
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        start=self._u[name], getter=_getter(self._u, name),
                                        setter=_setter(self._u, name)), nested=False)
        for name in self._y:
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous, getter=_getter(self._y, name)),
                                   nested=False)
        for name in self._p:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        start=self._p[name], getter=_getter(self._p, name),
                                        setter=_setter(self._p, name)), nested=False)
        self._context = None
        self._diagram_view = None
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        # Parameters are fixed (set before initialisation): the context takes them here.
        self._diagram_view = self._diagram()
        for i, (name, _) in enumerate(self.spec["inputs"]):
            self._diagram_view.input_ports[i].fix_value(np.asarray(self._u[name], dtype=np.float64))
        self._context = self._diagram_view.create_context(time=self._t0)
        self._read_outputs(self._diagram_view)

    def do_step(self, current_time: float, step_size: float) -> bool:
        from jaxonomy.simulation.simulator import simulate_segment

        diagram = self._diagram_view
        t1 = float(current_time) + float(step_size)
        for i, (name, _) in enumerate(self.spec["inputs"]):
            diagram.input_ports[i].fix_value(np.asarray(self._u[name], dtype=np.float64))
        res = simulate_segment(diagram, self._context, (float(current_time), t1), self._t0,
                               options=self.spec["options"])
        self._context = res.context
        self._read_outputs(diagram)
        return True

    def _diagram(self):
        diagram = self.spec["diagram"]
        if self._p:
            current = {name: self._p[name] for name, _ in self.spec["parameters"]}
            if current != dict(self.spec["parameters"]):
                diagram = diagram.with_parameters(current)
        return diagram

    def _read_outputs(self, diagram) -> None:
        for i, name in enumerate(self.spec["outputs"]):
            self._y[name] = float(np.asarray(diagram.output_ports[i].eval(self._context)).reshape(()))


def _getter(store: dict, name: str):
    return lambda: store[name]


def _setter(store: dict, name: str):
    def set_value(value: Any) -> None:
        store[name] = float(value)

    return set_value
