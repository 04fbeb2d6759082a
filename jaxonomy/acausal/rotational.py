"""Rotational mechanics: flanges carry the angle `phi` (rad) and the torque `tau`
(N m, positive into the component)."""

from __future__ import annotations

from typing import Any

import sympy as sp

from . import _mechanics as m
from .core import EqnEnv

__all__ = ["Inertia", "Spring", "Damper", "TorqueSource", "SpeedSource", "FixedAngle", "MotionSensor",
           "TorqueSensor", "GearRatio", "Friction", "IdealWheel", "LeadScrew"]


class _Rot:
    domain, pot, flow = "rotational", "phi", "tau"


class Inertia(_Rot, m.Body):
    """`I w' = tau` on `"flange"`, `w = phi'`."""

    inertia_symbol = "I"

    def __init__(self, ev: EqnEnv, name: str | None = None, I: float = 1.0, initial_velocity: Any = 0.0,  # noqa: E741
                 initial_velocity_fixed: bool = False, initial_angle: Any = 0.0,
                 initial_angle_fixed: bool = False) -> None:
        super().__init__(ev, name, I, initial_velocity, initial_velocity_fixed, initial_angle, initial_angle_fixed)


def _ics(kw: dict) -> dict:
    out = {}
    for side in ("A", "B"):
        out[f"x_{side}"] = kw.get(f"initial_angle_{side}")
        out[f"x_{side}_fixed"] = kw.get(f"initial_angle_{side}_fixed", False)
        out[f"v_{side}"] = kw.get(f"initial_velocity_{side}")
        out[f"v_{side}_fixed"] = kw.get(f"initial_velocity_{side}_fixed", False)
    return out


class Spring(_Rot, m.SpringBase):
    """Torsion spring `tau = K (phi_b - phi_a)`; optional `initial_angle_A/B`,
    `initial_velocity_A/B` (+`_fixed`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, K: float = 1.0, **ics: Any) -> None:
        super().__init__(ev, name, K, _ics(ics))


class Damper(_Rot, m.DamperBase):
    """Rotational damper `tau = D (w_b - w_a)`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, D: float = 1.0, **ics: Any) -> None:
        super().__init__(ev, name, D, _ics(ics))


class TorqueSource(_Rot, m.EffortSource):
    """Torque `tau` on flange_b (parameter, or input `"<name>_tau"`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, tau: float = 0.0, enable_torque_port: bool = False,
                 enable_flange_b: bool = True) -> None:
        super().__init__(ev, name, "tau", tau, enable_torque_port, enable_flange_b)


class SpeedSource(_Rot, m.VelocitySource):
    """Speed `w_ref` of flange_b relative to flange_a (parameter, or input `"<name>_w_ref"`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, w_ref: float = 0.0, enable_speed_port: bool = False,
                 enable_flange_b: bool = True) -> None:
        super().__init__(ev, name, "w_ref", w_ref, enable_speed_port, enable_flange_b)


class FixedAngle(_Rot, m.FixedBase):
    """`"flange"` held at `initial_angle`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, initial_angle: float = 0.0) -> None:
        super().__init__(ev, name, "initial_angle", initial_angle)


class MotionSensor(_Rot, m.MotionSensorBase):
    """Outputs `"<name>_angle"`, `"<name>_velocity"`, `"<name>_acceleration"` as enabled."""

    def __init__(self, ev: EqnEnv, name: str | None = None, enable_flange_b: bool = True,
                 enable_angle_port: bool = False, enable_velocity_port: bool = True,
                 enable_acceleration_port: bool = False) -> None:
        super().__init__(ev, name, enable_flange_b, enable_angle_port, enable_velocity_port,
                         enable_acceleration_port, ("angle", "velocity", "acceleration"))


class TorqueSensor(_Rot, m.FlowSensorBase):
    """Output `"<name>_tau"`: the torque through it."""

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        super().__init__(ev, name, "tau")


class GearRatio(_Rot, m._Mech):
    """Ideal gear: `phi_a = ratio phi_b`, `tau_b = -ratio tau_a` (lossless)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, ratio: float = 1.0) -> None:
        super().__init__(ev, name)
        r = self.declare_parameter("ratio", ratio)
        if float(ratio) == 0:
            from .errors import AcausalModelError
            raise AcausalModelError(f"GearRatio '{self.name}': ratio must not be 0")
        a, b = self._flange("flange_a"), self._flange("flange_b")
        self.add_eqs(sp.Eq(a.potential, r * b.potential), sp.Eq(b.flow, -r * a.flow))


class Friction(_Rot, m.FrictionBase):
    """Smooth friction on `flange_a`/`flange_b` (relative speed w = w_b - w_a):
    `tau = tanh(w / (0.1 Wbrk)) (Tc + (Tbrk - Tc) exp(-(w / Wbrk)^2)) + C w` (Tbrk defaults to
    Tc, C to 0): Coulomb torque Tc, a breakaway peak Tbrk near zero speed, viscous C."""

    def __init__(self, ev: EqnEnv, name: str | None = None, Tc: float = 1.0, Wbrk: float = 0.1, C: float | None = None,
                 Tbrk: float | None = None) -> None:
        super().__init__(ev, name, Tc, Wbrk, C, Tbrk, ("Tc", "Wbrk", "C", "Tbrk"))


class IdealWheel(_Rot, m._Mech):
    """Rolling without slip: rotational `"flange"` to translational `"flange_t"`,
    `x = r phi`, `f r = -tau` at the translational side."""

    def __init__(self, ev: EqnEnv, name: str | None = None, r: float = 1.0) -> None:
        super().__init__(ev, name)
        rr = self.declare_parameter("r", r, positive=True)
        fl = self._flange("flange")
        ft = self.declare_port("flange_t", "translational", "x", "f")
        self.add_eqs(sp.Eq(ft.potential, rr * fl.potential), sp.Eq(fl.flow, -rr * ft.flow))


class LeadScrew(_Rot, m._Mech):
    """Screw of `pitch` metres per turn: rotational `"flange"` to translational `"flange_t"`,
    `x = pitch phi / (2 pi)`, `tau = -pitch f / (2 pi)` (lossless)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, pitch: float = 0.01) -> None:
        super().__init__(ev, name)
        p = self.declare_parameter("pitch", pitch, positive=True)
        fl = self._flange("flange")
        ft = self.declare_port("flange_t", "translational", "x", "f")
        self.add_eqs(sp.Eq(ft.potential, p * fl.potential / (2 * sp.pi)),
                     sp.Eq(fl.flow, -p * ft.flow / (2 * sp.pi)))
