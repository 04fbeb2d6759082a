"""Cross-domain couplings (wheel, lead screw), friction and the hard stop against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from jaxonomy.acausal import AcausalDiagram, EqnEnv
from jaxonomy.acausal import component_library as cl
from jaxonomy.acausal import rotational as rot
from jaxonomy.acausal import translational as tr

from .helpers import compile_block, run


@pytest.mark.parametrize("kind", ["wheel", "screw"])
def test_torque_through_wheel_or_lead_screw_accelerates_a_mass(kind):
    tau, M, r, pitch = 2.0, 4.0, 0.5, 0.02
    ev, ad = EqnEnv(), AcausalDiagram()
    src = rot.TorqueSource(ev, name="src", tau=tau, enable_flange_b=False)
    conv = rot.IdealWheel(ev, name="conv", r=r) if kind == "wheel" else rot.LeadScrew(ev, name="conv", pitch=pitch)
    mass = tr.Mass(ev, name="m", M=M, initial_position_fixed=True, initial_velocity_fixed=True)
    ms = tr.MotionSensor(ev, name="ms", enable_position_port=True)
    ad.connect(src, "flange", conv, "flange")
    ad.connect(conv, "flange_t", mass, "flange")
    ad.connect(ms, "flange_a", mass, "flange")
    t, y = run(compile_block(ev, ad), 2.0, ["ms_position"])
    force = tau / r if kind == "wheel" else 2 * np.pi * tau / pitch
    np.testing.assert_allclose(y["ms_position"], force / (2 * M) * t ** 2, atol=1e-8 * force)


def test_viscous_friction_decays_like_a_damper():
    J, c, w0 = 0.5, 0.3, 4.0
    ev, ad = EqnEnv(), AcausalDiagram()
    j = rot.Inertia(ev, name="j", I=J, initial_velocity=w0, initial_velocity_fixed=True)
    fr, fix = rot.Friction(ev, name="fr", Tc=0.0, C=c), rot.FixedAngle(ev, name="fix")
    ms = rot.MotionSensor(ev, name="ms", enable_flange_b=False)
    ad.connect(fix, "flange", fr, "flange_a")
    ad.connect(fr, "flange_b", j, "flange")
    ad.connect(ms, "flange_a", j, "flange")
    t, y = run(compile_block(ev, ad), 3.0, ["ms_velocity"])
    np.testing.assert_allclose(y["ms_velocity"], w0 * np.exp(-c * t / J), atol=1e-7)


def test_coulomb_friction_brakes_at_constant_rate():
    M, Fc, v0 = 2.0, 3.0, 5.0
    ev, ad = EqnEnv(), AcausalDiagram()
    m = tr.Mass(ev, name="m", M=M, initial_velocity=v0, initial_velocity_fixed=True)
    fr, wall = tr.Friction(ev, name="fr", Fc=Fc, Vbrk=1e-3), tr.FixedPosition(ev, name="wall")
    ms = tr.MotionSensor(ev, name="ms")
    ad.connect(wall, "flange", fr, "flange_a")
    ad.connect(fr, "flange_b", m, "flange")
    ad.connect(ms, "flange_a", m, "flange")
    t, y = run(compile_block(ev, ad), 1.0, ["ms_velocity"], method="bdf", rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(y["ms_velocity"], v0 - Fc / M * t, atol=1e-6)  # far from v = 0: tanh = 1


def test_hard_stop_holds_a_pushed_mass_at_its_static_deflection():
    F, K, gap, x0 = 10.0, 1e3, 0.1, 1.0
    ev, ad = EqnEnv(), AcausalDiagram()
    wall = tr.FixedPosition(ev, name="wall")
    stop = tr.HardStop(ev, name="stop", gap=gap, K=K, D=50.0)
    m = tr.Mass(ev, name="m", M=1.0, initial_position=x0, initial_position_fixed=True, initial_velocity_fixed=True)
    push = tr.ForceSource(ev, name="push", f=-F, enable_flange_b=False)  # towards the wall
    ms = tr.MotionSensor(ev, name="ms", enable_position_port=True)
    ad.connect(wall, "flange", stop, "flange_a")
    ad.connect(stop, "flange_b", m, "flange")
    ad.connect(push, "flange", m, "flange")
    ad.connect(ms, "flange_a", m, "flange")
    t, y = run(compile_block(ev, ad), 6.0, ["ms_position"], method="bdf", rtol=1e-9, atol=1e-11)
    free = t < 0.3  # before contact: x0 - F t^2 / 2
    np.testing.assert_allclose(y["ms_position"][free], x0 - F / 2 * t[free] ** 2, atol=1e-7)
    assert abs(y["ms_position"][-1] - (gap - F / K)) < 1e-6  # static deflection F / K into the gap
    assert cl.HardStop is tr.HardStop and cl.RotationalSpring is rot.Spring
