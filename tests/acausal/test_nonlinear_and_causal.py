"""A diode rectifier against SciPy Radau on the same equations, and acausal blocks with causal
ports inside an ordinary diagram (a DC motor under PI speed control)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import jaxonomy as jx
from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, EqnEnv
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import rotational as rot
from jaxonomy.library import Adder, Constant, Gain, Integrator

from .helpers import run

A, F, RS, RL, C = 5.0, 50.0, 10.0, 1000.0, 1e-5
IDS, RP, VT = 1e-6, 1e8, 0.04


def _rectifier():
    ev, ad = EqnEnv(), AcausalDiagram()
    src = elec.ACVoltageSource(ev, name="src", amplitude=A, frequency=F)
    rs = elec.Resistor(ev, name="rs", R=RS)
    d = elec.Diode(ev, name="d", Ids=IDS, Rp=RP, Vt=VT)
    c = elec.Capacitor(ev, name="c", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    rl, g = elec.Resistor(ev, name="rl", R=RL), elec.Ground(ev, name="g")
    vm = elec.VoltageSensor(ev, name="vm")
    ad.connect(src, "p", rs, "p")
    ad.connect(rs, "n", d, "p")
    ad.connect(d, "n", c, "p")
    ad.connect(c, "p", rl, "p")
    ad.connect(c, "n", rl, "n")
    ad.connect(rl, "n", src, "n")
    ad.connect(src, "n", g, "p")
    ad.connect(vm, "p", c, "p")
    ad.connect(vm, "n", g, "p")
    return AcausalCompiler(ev, ad)


def _reference(t_end, t_eval):
    """The same equations: the diode voltage solves Rs i(vd) + vd = vs - vc (brentq), C vc' = i - vc/RL."""

    def i_d(vd):
        return IDS * np.expm1(vd / VT) + vd / RP

    def rhs(t, y):
        vc = y[0]
        vs = A * np.sin(2 * np.pi * F * t)
        rhs_v = vs - vc
        vd = brentq(lambda v: RS * i_d(v) + v - rhs_v, min(rhs_v, 0.0) - 1.0, max(rhs_v, 0.0) + 1.0, xtol=1e-15,
                    rtol=1e-15)
        return [(i_d(vd) - vc / RL) / C]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0], method="Radau", rtol=1e-10, atol=1e-12, dense_output=True)
    return sol.sol(t_eval)[0]


@pytest.mark.slow  # the Radau reference solves the diode equation by brentq in Python at each evaluation
def test_diode_rectifier_against_radau():
    compiler = _rectifier()
    block = compiler(name="rect")
    assert any(k == "algebraic" for _, k in block.continuous_state_layout())  # the diode loop stays implicit
    t_end = 0.04
    # (The engine's BDF stops with a step-size underflow at rtol=1e-10 on this DAE; 1e-8 gives ~1e-8 here.)
    t, y = run(block, t_end, ["vm_v"], method="bdf", rtol=1e-8, atol=1e-10)
    ref = _reference(t_end, t)
    assert y["vm_v"].max() > 3.0  # it does rectify
    assert np.max(np.abs(y["vm_v"] - ref)) < 1e-6 * A


def _motor_plant():
    ev, ad = EqnEnv(), AcausalDiagram()
    vs = elec.VoltageSource(ev, name="vs", enable_voltage_port=True)
    g = elec.Ground(ev, name="g")
    motor = elec.DCMotorSimple(ev, name="motor", R=1.0, Kt=0.1, Ke=0.1, J=0.01, B=0.001)
    load = rot.Inertia(ev, name="load", I=0.02)
    speed = rot.MotionSensor(ev, name="speed", enable_flange_b=False)
    ad.connect(vs, "p", motor, "p")
    ad.connect(motor, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(motor, "flange", load, "flange")
    ad.connect(speed, "flange_a", load, "flange")
    return AcausalCompiler(ev, ad)(name="plant")


def test_causal_ports_in_a_diagram_with_a_pi_controller():
    plant = _motor_plant()
    assert [p.name for p in plant.input_ports] == ["vs_v"]
    assert [p.name for p in plant.output_ports] == ["speed_velocity"]
    assert plant.get_feedthrough() == []  # speed does not depend on the voltage directly: no algebraic loop
    builder = jx.DiagramBuilder()
    p = builder.add(plant)
    ref = builder.add(Constant(10.0, name="ref"))
    err = builder.add(Adder(2, operators="+-", name="err"))
    kp = builder.add(Gain(2.0, name="kp"))
    ki = builder.add(Gain(5.0, name="ki"))
    integ = builder.add(Integrator(0.0, name="integ"))
    pi = builder.add(Adder(2, name="pi"))
    builder.connect(ref.output_ports[0], err.input_ports[0])
    builder.connect(p.output_ports[0], err.input_ports[1])
    builder.connect(err.output_ports[0], kp.input_ports[0])
    builder.connect(err.output_ports[0], ki.input_ports[0])
    builder.connect(ki.output_ports[0], integ.input_ports[0])
    builder.connect(kp.output_ports[0], pi.input_ports[0])
    builder.connect(integ.output_ports[0], pi.input_ports[1])
    builder.connect(pi.output_ports[0], p.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 8.0),
                      recorded_signals={"w": p.output_ports[0], "u": pi.output_ports[0]},
                      options=jx.SimulatorOptions(rtol=1e-9, atol=1e-11))
    w = np.asarray(res.outputs["w"])
    assert abs(w[-1] - 10.0) < 1e-2  # integral action removes the steady-state error
    # The same loop written by hand as an ODE: x = (w, integral of the error).
    J, B, R, Kt, Ke = 0.03, 0.001, 1.0, 0.1, 0.1

    def rhs(t, s):
        om, ie = s
        e = 10.0 - om
        u = 2.0 * e + ie
        return [(Kt * (u - Ke * om) / R - B * om) / J, 5.0 * e]

    ode = solve_ivp(rhs, (0, 8.0), [0.0, 0.0], rtol=1e-11, atol=1e-12, dense_output=True)
    np.testing.assert_allclose(w, ode.sol(np.asarray(res.time))[0], atol=1e-5)
