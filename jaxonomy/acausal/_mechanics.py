"""Components shared by the rotational and translational domains, written once for a
potential (angle `phi` / position `x`) and a flow (torque `tau` / force `f`). Flows are
positive into the component; a source delivers `-flow` at its driven flange."""

from __future__ import annotations

from typing import Any

import sympy as sp

from .core import Component, EqnEnv


class _Mech(Component):
    domain = ""
    pot = ""
    flow = ""

    def _flange(self, name: str):
        return self.declare_port(name, self.domain, self.pot, self.flow)

    def _ic(self, port, value: Any, fixed: bool, velocity: bool = False) -> None:
        """An initial value on a flange's position (or velocity)."""
        if value is None:
            return
        if velocity:
            w = self.declare_variable(f"{port.name}_speed", value, fixed)
            self.add_eqs(sp.Eq(w, self.der(port.potential)))
        else:
            var = self.variables[f"{port.name}_{self.pot}"]
            var.ic = self._scalar(f"initial {self.pot} of {port.name}", value)
            var.ic_fixed = bool(fixed)


class Body(_Mech):
    """Inertia / mass on one flange `"flange"`: `m v' = flange flow`, `v = pos'`."""

    inertia_symbol = ""

    def __init__(self, ev: EqnEnv, name: str | None, inertia: float, v0: Any, v0_fixed: bool, x0: Any,
                 x0_fixed: bool) -> None:
        super().__init__(ev, name)
        m = self.declare_parameter(self.inertia_symbol, inertia, positive=True)
        fl = self._flange("flange")
        vname = "w" if self.domain == "rotational" else "v"
        v = self.declare_variable(vname, v0, v0_fixed)
        self._ic(fl, x0, x0_fixed)
        self.add_eqs(sp.Eq(v, self.der(fl.potential)), sp.Eq(m * self.der(v), fl.flow))


class _TwoFlange(_Mech):
    def __init__(self, ev: EqnEnv, name: str | None, ics: dict) -> None:
        super().__init__(ev, name)
        self.a = self._flange("flange_a")
        self.b = self._flange("flange_b")
        for key, port in (("A", self.a), ("B", self.b)):
            self._ic(port, ics.get(f"x_{key}"), ics.get(f"x_{key}_fixed", False))
            self._ic(port, ics.get(f"v_{key}"), ics.get(f"v_{key}_fixed", False), velocity=True)


class SpringBase(_TwoFlange):
    """`flow = K (pos_b - pos_a)` at flange_b, minus that at flange_a."""

    def __init__(self, ev, name, K, ics) -> None:
        super().__init__(ev, name, ics)
        k = self.declare_parameter("K", K, nonnegative=True)
        flow = k * (self.b.potential - self.a.potential)
        self.add_eqs(sp.Eq(self.b.flow, flow), sp.Eq(self.a.flow, -self.b.flow))


class DamperBase(_TwoFlange):
    """`flow = D (vel_b - vel_a)` at flange_b, minus that at flange_a."""

    def __init__(self, ev, name, D, ics) -> None:
        super().__init__(ev, name, ics)
        d = self.declare_parameter("D", D, nonnegative=True)
        flow = d * (self.der(self.b.potential) - self.der(self.a.potential))
        self.add_eqs(sp.Eq(self.b.flow, flow), sp.Eq(self.a.flow, -self.b.flow))


class EffortSource(_Mech):
    """Applies the flow `value` to flange_b (reaction on flange_a), or to `"flange"` with
    `enable_flange_b=False`."""

    def __init__(self, ev, name, symbol: str, value, enable_port: bool, enable_flange_b: bool) -> None:
        super().__init__(ev, name)
        src = self.declare_input(symbol) if enable_port else self.declare_parameter(symbol, value)
        if enable_flange_b:
            a, b = self._flange("flange_a"), self._flange("flange_b")
            self.add_eqs(sp.Eq(b.flow, -src), sp.Eq(a.flow, src))
        else:
            fl = self._flange("flange")
            self.add_eqs(sp.Eq(fl.flow, -src))


class VelocitySource(_Mech):
    """Imposes the speed `vel_b - vel_a = value` (or of `"flange"` with `enable_flange_b=False`)."""

    def __init__(self, ev, name, symbol: str, value, enable_port: bool, enable_flange_b: bool) -> None:
        super().__init__(ev, name)
        src = self.declare_input(symbol) if enable_port else self.declare_parameter(symbol, value)
        if enable_flange_b:
            a, b = self._flange("flange_a"), self._flange("flange_b")
            self.add_eqs(sp.Eq(self.der(b.potential) - self.der(a.potential), src), sp.Eq(a.flow, -b.flow))
        else:
            fl = self._flange("flange")
            self.add_eqs(sp.Eq(self.der(fl.potential), src))


class FixedBase(_Mech):
    """Holds `"flange"` at a fixed position (parameter `initial_<pos>`)."""

    is_reference = True

    def __init__(self, ev, name, symbol: str, value) -> None:
        super().__init__(ev, name)
        fl = self._flange("flange")
        x0 = self.declare_parameter(symbol, value)
        self.add_eqs(sp.Eq(fl.potential, x0))


class MotionSensorBase(_Mech):
    """Outputs the position, velocity and acceleration of flange_a (relative to flange_b
    with `enable_flange_b=True`); no flow."""

    def __init__(self, ev, name, enable_flange_b: bool, pos: bool, vel: bool, acc: bool, names: tuple) -> None:
        super().__init__(ev, name)
        a = self._flange("flange_a")
        rel = a.potential
        self.add_eqs(sp.Eq(a.flow, 0))
        if enable_flange_b:
            b = self._flange("flange_b")
            self.add_eqs(sp.Eq(b.flow, 0))
            rel = a.potential - b.potential
        x = self.declare_variable("rel")
        self.add_eqs(sp.Eq(x, rel))
        if pos:
            self.declare_output(names[0], x)
        if vel or acc:
            v = self.declare_variable("rel_speed")
            self.add_eqs(sp.Eq(v, self.der(x)))
            if vel:
                self.declare_output(names[1], v)
            if acc:
                self.declare_output(names[2], self.der(v))


class FlowSensorBase(_Mech):
    """Outputs the flow through it (flange_a to flange_b); no relative motion."""

    def __init__(self, ev, name, out: str) -> None:
        super().__init__(ev, name)
        a, b = self._flange("flange_a"), self._flange("flange_b")
        self.add_eqs(sp.Eq(a.potential, b.potential), sp.Eq(a.flow, -b.flow))
        self.declare_output(out, a.flow)


class FrictionBase(_Mech):
    """Smooth Coulomb + breakaway + viscous friction between flange_a and flange_b."""

    def __init__(self, ev, name, Fc, Vbrk, C, Fbrk, symbols: tuple) -> None:
        super().__init__(ev, name)
        fc = self.declare_parameter(symbols[0], Fc, nonnegative=True)
        vb = self.declare_parameter(symbols[1], Vbrk, positive=True)
        c = self.declare_parameter(symbols[2], 0.0 if C is None else C, nonnegative=True)
        fb = self.declare_parameter(symbols[3], Fc if Fbrk is None else Fbrk, nonnegative=True)
        a, b = self._flange("flange_a"), self._flange("flange_b")
        v = self.der(b.potential) - self.der(a.potential)
        flow = sp.tanh(v / (vb / 10)) * (fc + (fb - fc) * sp.exp(-(v / vb) ** 2)) + c * v
        self.add_eqs(sp.Eq(b.flow, flow), sp.Eq(a.flow, -b.flow))
