"""Thermal components: ports carry the temperature `T` (K) and the heat flow `Q` (W,
positive into the component)."""

from __future__ import annotations

import sympy as sp

from .core import Component, EqnEnv

__all__ = ["HeatCapacitor", "Insulator", "Radiation", "TemperatureSource", "HeatflowSource", "TemperatureSensor",
           "HeatflowSensor"]

_SIGMA = 5.670374419e-8  # Stefan-Boltzmann, W/(m^2 K^4)


def _port(comp: Component, name: str):
    return comp.declare_port(name, "thermal", "T", "Q")


class HeatCapacitor(Component):
    """`C T' = Q` on `"port"`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, C: float = 1.0, initial_temperature: float = 300.0,
                 initial_temperature_fixed: bool = False) -> None:
        super().__init__(ev, name)
        c = self.declare_parameter("C", C, positive=True)
        port = _port(self, "port")
        T = self.declare_variable("T", initial_temperature, initial_temperature_fixed)
        self.add_eqs(sp.Eq(T, port.potential), sp.Eq(c * self.der(T), port.flow))


class _TwoPort(Component):
    def __init__(self, ev: EqnEnv, name: str | None) -> None:
        super().__init__(ev, name)
        self.a, self.b = _port(self, "port_a"), _port(self, "port_b")
        self.add_eqs(sp.Eq(self.a.flow, -self.b.flow))


class Insulator(_TwoPort):
    """Thermal resistance: `Q = (T_a - T_b) / R` from port_a to port_b (R from the input
    `"<name>_R"` with `enable_resistance_port=True`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, R: float = 1.0,
                 enable_resistance_port: bool = False) -> None:
        super().__init__(ev, name)
        r = self.declare_input("R", 1.0) if enable_resistance_port else self.declare_parameter("R", R, positive=True)
        self.add_eqs(sp.Eq(self.a.flow * r, self.a.potential - self.b.potential))


class Radiation(_TwoPort):
    """`Q = Gr sigma (T_a^4 - T_b^4)`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, Gr: float = 1.0, enable_Gr_port: bool = False) -> None:
        super().__init__(ev, name)
        gr = self.declare_input("Gr", 1.0) if enable_Gr_port else self.declare_parameter("Gr", Gr, nonnegative=True)
        self.add_eqs(sp.Eq(self.a.flow, gr * _SIGMA * (self.a.potential ** 4 - self.b.potential ** 4)))


class TemperatureSource(Component):
    """`"port"` held at `temperature` (or the input `"<name>_temperature"`)."""

    is_reference = True

    def __init__(self, ev: EqnEnv, name: str | None = None, temperature: float = 300.0,
                 enable_temperature_port: bool = False) -> None:
        super().__init__(ev, name)
        port = _port(self, "port")
        src = (self.declare_input("temperature", temperature) if enable_temperature_port
               else self.declare_parameter("temperature", temperature))
        self.add_eqs(sp.Eq(port.potential, src))


class HeatflowSource(Component):
    """Delivers `Q_flow` into what port_b (or `"port"`, with `enable_port_b=False`) connects to,
    taking it from port_a."""

    def __init__(self, ev: EqnEnv, name: str | None = None, Q_flow: float = 0.0, enable_heat_port: bool = False,
                 enable_port_b: bool = True) -> None:
        super().__init__(ev, name)
        q = self.declare_input("Q_flow") if enable_heat_port else self.declare_parameter("Q_flow", Q_flow)
        if enable_port_b:
            a, b = _port(self, "port_a"), _port(self, "port_b")
            self.add_eqs(sp.Eq(b.flow, -q), sp.Eq(a.flow, q))
        else:
            self.add_eqs(sp.Eq(_port(self, "port").flow, -q))


class TemperatureSensor(Component):
    """Output `"<name>_T"`: T_a (minus T_b with `enable_port_b=True`); no heat flow."""

    def __init__(self, ev: EqnEnv, name: str | None = None, enable_port_b: bool = True) -> None:
        super().__init__(ev, name)
        a = _port(self, "port_a")
        self.add_eqs(sp.Eq(a.flow, 0))
        value = a.potential
        if enable_port_b:
            b = _port(self, "port_b")
            self.add_eqs(sp.Eq(b.flow, 0))
            value = a.potential - b.potential
        self.declare_output("T", value)


class HeatflowSensor(_TwoPort):
    """Output `"<name>_Q_flow"`: the heat flow from port_a to port_b; no temperature drop."""

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        super().__init__(ev, name)
        self.add_eqs(sp.Eq(self.a.potential, self.b.potential))
        self.declare_output("Q_flow", self.a.flow)
