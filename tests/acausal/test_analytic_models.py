"""Ten acausal models against their closed-form solutions (to 1e-6)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from jaxonomy.acausal import AcausalDiagram, EqnEnv
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import rotational as rot
from jaxonomy.acausal import thermal as th
from jaxonomy.acausal import translational as tr

from .helpers import compile_block, run, series_loop

TOL = 1e-6
ERRORS: dict[str, float] = {}


def _check(name, err):
    ERRORS[name] = err
    assert err < TOL, f"{name}: max error {err:.3g}"


def _series_rlc(R, L, C, V, t_end):
    ev, ad = EqnEnv(), AcausalDiagram()
    vs = elec.VoltageSource(ev, name="vs", v=V)
    r = elec.Resistor(ev, name="r", R=R)
    ind = elec.Inductor(ev, name="l", L=L, initial_current=0.0, initial_current_fixed=True)
    c = elec.Capacitor(ev, name="c", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    g = elec.Ground(ev, name="g")
    vm = elec.VoltageSensor(ev, name="vm")
    series_loop(ad, vs, [r, ind, c], g, vm)
    return run(compile_block(ev, ad), t_end, ["vm_v"])


def test_rc_charge():
    R, C, V = 1.5, 0.4, 2.0
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=V), elec.Resistor(ev, name="r", R=R)
    c = elec.Capacitor(ev, name="c", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    g, vm = elec.Ground(ev, name="g"), elec.VoltageSensor(ev, name="vm")
    series_loop(ad, vs, [r, c], g, vm)
    t, y = run(compile_block(ev, ad), 3.0, ["vm_v"])
    _check("RC charge", np.max(np.abs(y["vm_v"] - V * (1 - np.exp(-t / (R * C))))))


@pytest.mark.parametrize("R", [0.5, 5.0], ids=["underdamped", "overdamped"])
def test_rlc_step(R):
    L, C, V = 1.0, 0.5, 1.0
    t, y = _series_rlc(R, L, C, V, 6.0)
    a, w0 = R / (2 * L), 1 / np.sqrt(L * C)
    if a < w0:
        wd = np.sqrt(w0 ** 2 - a ** 2)
        ref = V * (1 - np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t)))
    else:
        s1, s2 = -a + np.sqrt(a ** 2 - w0 ** 2), -a - np.sqrt(a ** 2 - w0 ** 2)
        ref = V * (1 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    _check(f"RLC step ({'under' if a < w0 else 'over'}damped)", np.max(np.abs(y["vm_v"] - ref)))


def test_torsional_oscillator():
    J, K, th0 = 0.5, 8.0, 0.3
    ev, ad = EqnEnv(), AcausalDiagram()
    inertia = rot.Inertia(ev, name="j", I=J, initial_angle=th0, initial_angle_fixed=True, initial_velocity=0.0,
                          initial_velocity_fixed=True)
    spring, fixed = rot.Spring(ev, name="k", K=K), rot.FixedAngle(ev, name="fix")
    sensor = rot.MotionSensor(ev, name="ms", enable_flange_b=False, enable_angle_port=True)
    ad.connect(fixed, "flange", spring, "flange_a")
    ad.connect(spring, "flange_b", inertia, "flange")
    ad.connect(sensor, "flange_a", inertia, "flange")
    t, y = run(compile_block(ev, ad), 4.0, ["ms_angle", "ms_velocity"])
    w = np.sqrt(K / J)
    err = max(np.max(np.abs(y["ms_angle"] - th0 * np.cos(w * t))),
              np.max(np.abs(y["ms_velocity"] + th0 * w * np.sin(w * t))) / w)
    _check("torsional oscillator", err)


def test_spring_mass_damper():
    M, K, D, x0 = 2.0, 10.0, 1.0, 0.1
    ev, ad = EqnEnv(), AcausalDiagram()
    mass = tr.Mass(ev, name="m", M=M, initial_position=x0, initial_position_fixed=True, initial_velocity=0.0,
                   initial_velocity_fixed=True)
    spring, damper = tr.Spring(ev, name="k", K=K), tr.Damper(ev, name="d", D=D)
    fixed = tr.FixedPosition(ev, name="wall")
    sensor = tr.MotionSensor(ev, name="ms", enable_position_port=True)
    for comp in (spring, damper):
        ad.connect(fixed, "flange", comp, "flange_a")
        ad.connect(comp, "flange_b", mass, "flange")
    ad.connect(sensor, "flange_a", mass, "flange")
    t, y = run(compile_block(ev, ad), 5.0, ["ms_position"])
    a, w0 = D / (2 * M), np.sqrt(K / M)
    wd = np.sqrt(w0 ** 2 - a ** 2)
    ref = x0 * np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t))
    _check("spring-mass-damper", np.max(np.abs(y["ms_position"] - ref)))


def test_thermal_rc():
    C, R, T0, Ta = 50.0, 0.04, 350.0, 300.0
    ev, ad = EqnEnv(), AcausalDiagram()
    cap = th.HeatCapacitor(ev, name="cap", C=C, initial_temperature=T0, initial_temperature_fixed=True)
    ins, amb = th.Insulator(ev, name="ins", R=R), th.TemperatureSource(ev, name="amb", temperature=Ta)
    sensor = th.TemperatureSensor(ev, name="ts", enable_port_b=False)
    ad.connect(cap, "port", ins, "port_a")
    ad.connect(ins, "port_b", amb, "port")
    ad.connect(sensor, "port_a", cap, "port")
    t, y = run(compile_block(ev, ad), 6.0, ["ts_T"])
    _check("thermal RC", np.max(np.abs(y["ts_T"] - (Ta + (T0 - Ta) * np.exp(-t / (R * C))))))


def test_dc_motor_speed_and_current():
    R, Kt, Ke, J, B, V = 2.0, 0.5, 0.5, 0.1, 0.05, 12.0
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, g = elec.VoltageSource(ev, name="vs", v=V), elec.Ground(ev, name="g")
    motor = elec.DCMotorSimple(ev, name="mot", R=R, Kt=Kt, Ke=Ke, J=J, B=B, initial_velocity=0.0,
                               initial_velocity_fixed=True)
    am = elec.CurrentSensor(ev, name="am")
    ms = rot.MotionSensor(ev, name="ms", enable_flange_b=False)
    ad.connect(vs, "p", am, "p")
    ad.connect(am, "n", motor, "p")
    ad.connect(motor, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(ms, "flange_a", motor, "flange")
    t, y = run(compile_block(ev, ad), 3.0, ["ms_velocity", "am_i"])
    tau = J / (B + Kt * Ke / R)
    w_inf = Kt * V / R / (B + Kt * Ke / R)
    w = w_inf * (1 - np.exp(-t / tau))
    i = (V - Ke * w) / R
    err = max(np.max(np.abs(y["ms_velocity"] - w)), np.max(np.abs(y["am_i"] - i)))
    _check("DC motor speed and current", err)


def test_resistor_heat_port_into_heat_capacitor():
    R, V, C, T0 = 4.0, 2.0, 3.0, 290.0
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, g = elec.VoltageSource(ev, name="vs", v=V), elec.Ground(ev, name="g")
    r = elec.Resistor(ev, name="r", R=R, enable_heat_port=True)
    cap = th.HeatCapacitor(ev, name="cap", C=C, initial_temperature=T0, initial_temperature_fixed=True)
    ts = th.TemperatureSensor(ev, name="ts", enable_port_b=False)
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(r, "heat", cap, "port")
    ad.connect(ts, "port_a", cap, "port")
    t, y = run(compile_block(ev, ad), 2.0, ["ts_T"])
    _check("resistor heat port into heat capacitor", np.max(np.abs(y["ts_T"] - (T0 + V ** 2 / R * t / C))))


def test_two_coupled_oscillators():
    M, K = 1.0, 4.0
    ev, ad = EqnEnv(), AcausalDiagram()
    m1 = tr.Mass(ev, name="m1", M=M, initial_position=1.0, initial_position_fixed=True)
    m2 = tr.Mass(ev, name="m2", M=M, initial_position=0.0, initial_position_fixed=True)
    k1, k2, k3 = (tr.Spring(ev, name=f"k{i}", K=K) for i in (1, 2, 3))
    w1, w2 = tr.FixedPosition(ev, name="w1"), tr.FixedPosition(ev, name="w2")
    s1 = tr.MotionSensor(ev, name="s1", enable_position_port=True, enable_velocity_port=False)
    s2 = tr.MotionSensor(ev, name="s2", enable_position_port=True, enable_velocity_port=False)
    ad.connect(w1, "flange", k1, "flange_a")
    ad.connect(k1, "flange_b", m1, "flange")
    ad.connect(m1, "flange", k2, "flange_a")
    ad.connect(k2, "flange_b", m2, "flange")
    ad.connect(m2, "flange", k3, "flange_a")
    ad.connect(k3, "flange_b", w2, "flange")
    ad.connect(s1, "flange_a", m1, "flange")
    ad.connect(s2, "flange_a", m2, "flange")
    t, y = run(compile_block(ev, ad), 5.0, ["s1_position", "s2_position"])
    wa, wb = np.sqrt(K / M), np.sqrt(3 * K / M)
    err = max(np.max(np.abs(y["s1_position"] - (np.cos(wa * t) + np.cos(wb * t)) / 2)),
              np.max(np.abs(y["s2_position"] - (np.cos(wa * t) - np.cos(wb * t)) / 2)))
    _check("two coupled oscillators", err)


def test_motor_driving_inertia_load():
    R, K, L, J, JL, V = 1.0, 0.8, 0.05, 0.02, 0.1, 6.0
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, g = elec.VoltageSource(ev, name="vs", v=V), elec.Ground(ev, name="g")
    motor = elec.IdealMotor(ev, name="mot", R=R, K=K, L=L, J=J, initial_current_fixed=True,
                            initial_velocity_fixed=True)
    load = rot.Inertia(ev, name="load", I=JL)
    fix = rot.FixedAngle(ev, name="fix")
    ms = rot.MotionSensor(ev, name="ms", enable_flange_b=False)
    ad.connect(vs, "p", motor, "p")
    ad.connect(motor, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(motor, "shaft", load, "flange")
    ad.connect(motor, "housing", fix, "flange")
    ad.connect(ms, "flange_a", load, "flange")
    t, y = run(compile_block(ev, ad), 2.0, ["ms_velocity"])
    # x = (i, w): L i' = V - R i - K w, (J + JL) w' = K i; the step response by the matrix exponential.
    A = np.array([[-R / L, -K / L], [K / (J + JL), 0.0]])
    b = np.array([V / L, 0.0])
    xss = -np.linalg.solve(A, b)
    ref = np.array([(xss - expm(A * tk) @ xss)[1] for tk in t])
    _check("motor driving an inertia load", np.max(np.abs(y["ms_velocity"] - ref)))


def test_series_resonance():
    L, C, V = 0.5, 0.2, 1.0
    w0 = 1 / np.sqrt(L * C)
    ev, ad = EqnEnv(), AcausalDiagram()
    src = elec.ACVoltageSource(ev, name="src", amplitude=V, frequency=w0 / (2 * np.pi))
    ind = elec.Inductor(ev, name="l", L=L, initial_current_fixed=True)
    c = elec.Capacitor(ev, name="c", C=C, initial_voltage_fixed=True)
    g, vm = elec.Ground(ev, name="g"), elec.VoltageSensor(ev, name="vm")
    series_loop(ad, src, [ind, c], g, vm)
    t, y = run(compile_block(ev, ad), 5.0, ["vm_v"])
    q = V / (2 * L * w0 ** 2) * np.sin(w0 * t) - V / (2 * L * w0) * t * np.cos(w0 * t)
    _check("series resonance", np.max(np.abs(y["vm_v"] - q / C)))
