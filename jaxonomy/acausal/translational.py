"""Translational mechanics: flanges carry the position `x` (m) and the force `f`
(N, positive into the component)."""

from __future__ import annotations

from typing import Any

import sympy as sp

from . import _mechanics as m
from .core import EqnEnv

__all__ = ["Mass", "Spring", "Damper", "ForceSource", "SpeedSource", "FixedPosition", "MotionSensor",
           "ForceSensor", "Friction", "HardStop"]


class _Tr:
    domain, pot, flow = "translational", "x", "f"


class Mass(_Tr, m.Body):
    """`M v' = f` on `"flange"`, `v = x'`."""

    inertia_symbol = "M"

    def __init__(self, ev: EqnEnv, name: str | None = None, M: float = 1.0, initial_velocity: Any = 0.0,
                 initial_velocity_fixed: bool = False, initial_position: Any = 0.0,
                 initial_position_fixed: bool = False) -> None:
        super().__init__(ev, name, M, initial_velocity, initial_velocity_fixed, initial_position,
                         initial_position_fixed)


def _ics(kw: dict) -> dict:
    out = {}
    for side in ("A", "B"):
        out[f"x_{side}"] = kw.get(f"initial_position_{side}")
        out[f"x_{side}_fixed"] = kw.get(f"initial_position_{side}_fixed", False)
        out[f"v_{side}"] = kw.get(f"initial_velocity_{side}")
        out[f"v_{side}_fixed"] = kw.get(f"initial_velocity_{side}_fixed", False)
    return out


class Spring(_Tr, m.SpringBase):
    """`f = K (x_b - x_a)`; optional `initial_position_A/B`, `initial_velocity_A/B` (+`_fixed`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, K: float = 1.0, **ics: Any) -> None:
        super().__init__(ev, name, K, _ics(ics))


class Damper(_Tr, m.DamperBase):
    """`f = D (v_b - v_a)`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, D: float = 1.0, **ics: Any) -> None:
        super().__init__(ev, name, D, _ics(ics))


class ForceSource(_Tr, m.EffortSource):
    """Force `f` on flange_b (parameter, or input `"<name>_f"`)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, f: float = 0.0, enable_force_port: bool = False,
                 enable_flange_b: bool = True) -> None:
        super().__init__(ev, name, "f", f, enable_force_port, enable_flange_b)


class SpeedSource(_Tr, m.VelocitySource):
    """Speed `v_ref` of flange_b relative to flange_a."""

    def __init__(self, ev: EqnEnv, name: str | None = None, v_ref: float = 0.0, enable_speed_port: bool = False,
                 enable_flange_b: bool = True) -> None:
        super().__init__(ev, name, "v_ref", v_ref, enable_speed_port, enable_flange_b)


class FixedPosition(_Tr, m.FixedBase):
    """`"flange"` held at `initial_position`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, initial_position: float = 0.0) -> None:
        super().__init__(ev, name, "initial_position", initial_position)


class MotionSensor(_Tr, m.MotionSensorBase):
    """Outputs `"<name>_position"`, `"<name>_velocity"`, `"<name>_acceleration"` as enabled."""

    def __init__(self, ev: EqnEnv, name: str | None = None, enable_flange_b: bool = False,
                 enable_position_port: bool = False, enable_velocity_port: bool = True,
                 enable_acceleration_port: bool = False) -> None:
        super().__init__(ev, name, enable_flange_b, enable_position_port, enable_velocity_port,
                         enable_acceleration_port, ("position", "velocity", "acceleration"))


class ForceSensor(_Tr, m.FlowSensorBase):
    """Output `"<name>_f"`: the force through it."""

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        super().__init__(ev, name, "f")


class Friction(_Tr, m.FrictionBase):
    """Smooth friction, as rotational `Friction` with force `Fc`, breakaway `Fbrk` at speeds
    below `Vbrk`, viscous `C`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, Fc: float = 1.0, Vbrk: float = 0.1, C: float | None = None,
                 Fbrk: float | None = None) -> None:
        super().__init__(ev, name, Fc, Vbrk, C, Fbrk, ("Fc", "Vbrk", "C", "Fbrk"))


class HardStop(_Tr, m._Mech):
    """A contact that engages when flange_b comes closer than `gap` to flange_a
    (`x_b - x_a < gap`): then `f = K (gap - (x_b - x_a)) + D (v_a - v_b)` pushes them apart
    (0 otherwise). The contact is not an event: use BDF, whose step control resolves it."""

    def __init__(self, ev: EqnEnv, name: str | None = None, gap: float = 0.0, K: float = 1e5,
                 D: float = 100.0) -> None:
        super().__init__(ev, name)
        g = self.declare_parameter("gap", gap)
        k = self.declare_parameter("K", K, nonnegative=True)
        d = self.declare_parameter("D", D, nonnegative=True)
        a, b = self._flange("flange_a"), self._flange("flange_b")
        pen = g - (b.potential - a.potential)
        force = sp.Piecewise((k * pen + d * (self.der(a.potential) - self.der(b.potential)), pen > 0), (0, True))
        self.add_eqs(sp.Eq(b.flow, -force), sp.Eq(a.flow, force))
