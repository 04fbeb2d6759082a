"""Rotational mechanics: flanges carry the angle `phi` (rad) and the torque `tau`
(N m, positive into the component)."""

from __future__ import annotations

from typing import Any

import sympy as sp

from . import _mechanics as m
from .core import EqnEnv
from .electrical import check_table, piecewise_linear
from .errors import AcausalModelError

__all__ = ["Inertia", "Spring", "Damper", "TorqueSource", "SpeedSource", "FixedAngle", "MotionSensor",
           "TorqueSensor", "GearRatio", "Gear", "Clutch", "IdealPlanetary", "Engine", "Friction", "IdealWheel",
           "LeadScrew"]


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


class Gear(_Rot, m._Mech):
    """Gear of ratio `r` (`phi_a = r phi_b`) with efficiency `eff` in the direction the power
    flows: driven from flange_a the output torque is `r tau_a eff`, driven from flange_b
    the input side gets `tau_b eff / r`. With the table (`spd_pts` rad/s -> `trq_pts` N m) a
    speed-dependent loss torque `loss(|w_b|)` opposes flange_b's rotation as well (none at
    standstill: no stiction)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, r: float = 1.0, spd_pts: Any = None,
                 trq_pts: Any = None, eff: float = 1.0) -> None:
        super().__init__(ev, name)
        if float(r) == 0:
            raise AcausalModelError(f"Gear '{self.name}': parameter r must not be 0")
        if not 0 < float(eff) <= 1:
            raise AcausalModelError(f"Gear '{self.name}': parameter eff={eff!r} must be in (0, 1]")
        if (spd_pts is None) != (trq_pts is None):
            raise AcausalModelError(f"Gear '{self.name}': give both spd_pts and trq_pts (the loss table) or neither")
        rr = self.declare_parameter("r", r)
        e = self.declare_parameter("eff", eff, positive=True)
        a, b = self._flange("flange_a"), self._flange("flange_b")
        w_a, w_b = self.der(a.potential), self.der(b.potential)
        p_in = a.flow * w_a  # power into the gear at flange_a
        loss = sp.Integer(0)
        if spd_pts is not None:
            xs, ys = check_table(self, "spd_pts", spd_pts, "trq_pts", trq_pts)
            if (xs < 0).any() or (ys < 0).any():
                raise AcausalModelError(f"Gear '{self.name}': spd_pts and trq_pts must not be negative")
            loss = piecewise_linear(sp.Abs(w_b), xs, ys) * sp.sign(w_b)
        self.add_eqs(sp.Eq(a.potential, rr * b.potential),
                     sp.Eq(b.flow, sp.Piecewise((-rr * a.flow * e, p_in >= 0), (-rr * a.flow / e, True)) + loss))


class Clutch(_Rot, m._Mech):
    """Viscous (wet) clutch between flange_a and flange_b: `tau = k_clutch control (w_a - w_b)`
    passes from a to b; `control` in [0, 1] is the parameter or, with `enable_control_port=True`
    (the default), the input `"<name>_control"`."""

    def __init__(self, ev: EqnEnv, name: str | None = None, k_clutch: float = 10.0, enable_control_port: bool = True,
                 control: float = 1.0) -> None:
        super().__init__(ev, name)
        k = self.declare_parameter("k_clutch", k_clutch, nonnegative=True)
        u = self.declare_input("control", control) if enable_control_port else self.declare_parameter(
            "control", control)
        a, b = self._flange("flange_a"), self._flange("flange_b")
        self.add_eqs(sp.Eq(b.flow, k * u * (self.der(b.potential) - self.der(a.potential))),
                     sp.Eq(a.flow, -b.flow))


class IdealPlanetary(_Rot, m._Mech):
    """Planetary gear set with `r` = ring teeth / sun teeth, flanges `"carrier"`, `"sun"`,
    `"ring"`: `(1 + r) phi_carrier = phi_sun + r phi_ring`, `tau_ring = r tau_sun`,
    `tau_carrier = -(1 + r) tau_sun` (lossless)."""

    def __init__(self, ev: EqnEnv, name: str | None = None, r: float = 2.0) -> None:
        super().__init__(ev, name)
        rr = self.declare_parameter("r", r, positive=True)
        c, s_, ring = self._flange("carrier"), self._flange("sun"), self._flange("ring")
        self.add_eqs(sp.Eq((1 + rr) * c.potential, s_.potential + rr * ring.potential),
                     sp.Eq(ring.flow, rr * s_.flow), sp.Eq(c.flow, -(1 + rr) * s_.flow))


class Engine(_Rot, m._Mech):
    """A combustion engine as a torque source on `"flange"`: `tau = throttle peak(w)`, the
    peak-torque curve a table (`peak_trq_w` rad/s -> `peak_trq_t` N m) and the throttle in
    [0, 1] the causal input `"<name>_throttle"`; the block (housing) is fixed."""

    def __init__(self, ev: EqnEnv, name: str | None = None, peak_trq_w: Any = (0.0, 600.0),
                 peak_trq_t: Any = (100.0, 100.0)) -> None:
        super().__init__(ev, name)
        xs, ys = check_table(self, "peak_trq_w", peak_trq_w, "peak_trq_t", peak_trq_t)
        fl = self._flange("flange")
        thr = self.declare_input("throttle")
        w = self.declare_variable("w")
        self.add_eqs(sp.Eq(w, self.der(fl.potential)), sp.Eq(fl.flow, -thr * piecewise_linear(w, xs, ys)))
