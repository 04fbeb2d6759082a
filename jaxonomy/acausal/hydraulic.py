"""Incompressible hydraulics: ports carry the pressure `P` (Pa) and the mass flow `M`
(kg/s, positive into the component). There is no valve component; use a resistive Pipe."""

from __future__ import annotations

import dataclasses

import sympy as sp

from .core import Component, EqnEnv
from .errors import AcausalModelError

__all__ = ["HydraulicProperties", "Pipe", "PressureSource", "MassflowSource", "Accumulator", "PressureSensor",
           "MassflowSensor"]

_FLUIDS = {"water": 1000.0, "hydraulic_oil": 870.0}


@dataclasses.dataclass(frozen=True)
class HydraulicProperties:
    """The fluid's density (kg/m^3): `HydraulicProperties("water")` or `("hydraulic_oil")`."""

    fluid_name: str = "water"

    def __post_init__(self) -> None:
        if self.fluid_name not in _FLUIDS:
            raise AcausalModelError(
                f"HydraulicProperties: unknown fluid {self.fluid_name!r}; use one of {sorted(_FLUIDS)}")

    @property
    def density(self) -> float:
        return _FLUIDS[self.fluid_name]


def _port(comp: Component, name: str):
    return comp.declare_port(name, "hydraulic", "P", "M")


class Pipe(Component):
    """Linear resistance: `M = (P_a - P_b) / R` from port_a to port_b (R from the input
    `"<name>_R"` with `enable_resistance_port=True`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, R: float = 1.0,
                 enable_resistance_port: bool = False) -> None:
        super().__init__(ev, name)
        a, b = _port(self, "port_a"), _port(self, "port_b")
        r = self.declare_input("R", 1.0) if enable_resistance_port else self.declare_parameter("R", R, positive=True)
        self.add_eqs(sp.Eq(a.flow, -b.flow), sp.Eq(a.flow * r, a.potential - b.potential))


class PressureSource(Component):
    """`"port"` held at `pressure` (or the input `"<name>_pressure"`)."""

    is_reference = True

    def __init__(self, ev: EqnEnv, name: str | None = None, pressure: float = 0.1,
                 enable_pressure_port: bool = False) -> None:
        super().__init__(ev, name)
        port = _port(self, "port")
        src = self.declare_input("pressure", pressure) if enable_pressure_port else self.declare_parameter(
            "pressure", pressure)
        self.add_eqs(sp.Eq(port.potential, src))


class MassflowSource(Component):
    """Delivers the mass flow `M` into what `"port"` connects to (or the input `"<name>_M"`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, M: float = 1.0, enable_massflow_port: bool = False) -> None:
        super().__init__(ev, name)
        port = _port(self, "port")
        src = self.declare_input("M") if enable_massflow_port else self.declare_parameter("M", M)
        self.add_eqs(sp.Eq(port.flow, -src))


class Accumulator(Component):
    """Spring-loaded accumulator: piston `area`, spring rate `k`; the stored volume
    `V = area x` gives `P = k x / area`, so `P' = k M / (density area^2)`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, initial_pressure: float = 0.0,
                 initial_pressure_fixed: bool = False, area: float = 1.0, k: float = 1.0,
                 fluid: HydraulicProperties | None = None) -> None:
        super().__init__(ev, name)
        fluid = fluid or HydraulicProperties()
        port = _port(self, "port")
        a = self.declare_parameter("area", area, positive=True)
        kk = self.declare_parameter("k", k, positive=True)
        rho = self.declare_parameter("density", fluid.density, positive=True)
        P = self.declare_variable("P", initial_pressure, initial_pressure_fixed)
        self.add_eqs(sp.Eq(P, port.potential), sp.Eq(rho * a ** 2 * self.der(P), kk * port.flow))


class PressureSensor(Component):
    """Output `"<name>_P"`: the pressure at `"port"`; no flow."""

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        super().__init__(ev, name)
        port = _port(self, "port")
        self.add_eqs(sp.Eq(port.flow, 0))
        self.declare_output("P", port.potential)


class MassflowSensor(Component):
    """Output `"<name>_M"`: the mass flow from port_a to port_b; no pressure drop."""

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        super().__init__(ev, name)
        a, b = _port(self, "port_a"), _port(self, "port_b")
        self.add_eqs(sp.Eq(a.potential, b.potential), sp.Eq(a.flow, -b.flow))
        self.declare_output("M", a.flow)
