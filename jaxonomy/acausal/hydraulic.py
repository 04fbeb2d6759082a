"""Incompressible hydraulics: ports carry the pressure `P` (Pa) and the mass flow `M`
(kg/s, positive into the component). There is no valve component; use a resistive Pipe."""

from __future__ import annotations

import dataclasses

import sympy as sp

from .core import Component, EqnEnv
from .errors import AcausalModelError

__all__ = ["HydraulicProperties", "Pipe", "PressureSource", "MassflowSource", "Accumulator", "Pump",
           "HydraulicActuatorLinear", "PressureSensor", "MassflowSensor"]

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


class Pump(Component):
    """A pump driven by the shaft power of its causal input `"<name>_power"` (W), from
    `"port_a"` (inlet) to `"port_b"`: a linear curve `dP = dPmax (1 - Q / Qmax)` (dP = P_b - P_a,
    Q = M / density) whose best point, at dPmax / 2, turns the fraction `CoP` of the power into
    hydraulic power, so `Qmax = 4 CoP power / dPmax`; written `4 CoP power (dPmax - dP) = Q dPmax^2`
    (no flow without power)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, dPmax: float = 1.0, CoP: float = 1.0,
                 fluid: HydraulicProperties | None = None) -> None:
        super().__init__(ev, name)
        fluid = fluid or HydraulicProperties()
        a, b = _port(self, "port_a"), _port(self, "port_b")
        dpm = self.declare_parameter("dPmax", dPmax, positive=True)
        cop = self.declare_parameter("CoP", CoP, positive=True)
        if not float(CoP) <= 1:
            raise AcausalModelError(f"Pump '{self.name}': parameter CoP={CoP!r} must be in (0, 1]")
        rho = self.declare_parameter("density", fluid.density, positive=True)
        w = self.declare_input("power")
        self.add_eqs(sp.Eq(a.flow, -b.flow),
                     sp.Eq(4 * cop * w * (dpm - (b.potential - a.potential)), a.flow / rho * dpm ** 2))


class HydraulicActuatorLinear(Component):
    """A single-acting cylinder of piston `area` (m^2): the chamber on `"port"` fills as the rod
    `"flange_b"` extends from the body `"flange_a"` (translational; x = x_b - x_a):
    `M = density area x'`, and the pressure pushes them apart with `P area`
    (`flange_b.f = -P area`, `flange_a.f = P area`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, area: float = 1.0, initial_position_B: float = 0.0,
                 initial_position_B_fixed: bool = False, initial_position_A: float = 0.0,
                 initial_position_A_fixed: bool = False, fluid: HydraulicProperties | None = None) -> None:
        super().__init__(ev, name)
        fluid = fluid or HydraulicProperties()
        port = _port(self, "port")
        fa = self.declare_port("flange_a", "translational", "x", "f")
        fb = self.declare_port("flange_b", "translational", "x", "f")
        for key, flange, value, fixed in (("A", fa, initial_position_A, initial_position_A_fixed),
                                          ("B", fb, initial_position_B, initial_position_B_fixed)):
            var = self.variables[f"{flange.name}_x"]
            var.ic, var.ic_fixed = self._scalar(f"initial_position_{key}", value), bool(fixed)
        a = self.declare_parameter("area", area, positive=True)
        rho = self.declare_parameter("density", fluid.density, positive=True)
        self.add_eqs(sp.Eq(port.flow, rho * a * (self.der(fb.potential) - self.der(fa.potential))),
                     sp.Eq(fb.flow, -port.potential * a), sp.Eq(fa.flow, port.potential * a))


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
