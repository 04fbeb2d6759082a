"""Components added after the first ten models: electrical switch, transformer, ideal diode and
battery, the tabular cell, radiation, clutch, planetary and lossy gear (one block, no inputs),
and the input-driven engine, integrated motor, pump and hydraulic cylinder (one diagram) --
each against a closed form or SciPy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx
from jaxonomy.acausal import AcausalDiagram, AcausalModelError, EqnEnv
from jaxonomy.acausal import battery as bat
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import hydraulic as hyd
from jaxonomy.acausal import rotational as rot
from jaxonomy.acausal import thermal as th
from jaxonomy.acausal import translational as tr
from jaxonomy.library import Constant

from .helpers import compile_block, run

SIGMA = 5.670374419e-8


def _rc_through(ad, ev, tag, middle, pins=("p", "n"), R=1.0, C=1.0, V=1.0):
    """V source -> middle -> R -> C to ground; a voltage sensor on C."""
    vs = elec.VoltageSource(ev, name=f"{tag}_vs", v=V)
    r = elec.Resistor(ev, name=f"{tag}_r", R=R)
    c = elec.Capacitor(ev, name=f"{tag}_c", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    g = elec.Ground(ev, name=f"{tag}_g")
    vm = elec.VoltageSensor(ev, name=f"{tag}_vm")
    ad.connect(vs, "p", middle, pins[0])
    ad.connect(middle, pins[1], r, "p")
    ad.connect(r, "n", c, "p")
    ad.connect(c, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(vm, "p", c, "p")
    ad.connect(vm, "n", g, "p")


def _passive_block():
    ev, ad = EqnEnv(), AcausalDiagram()
    # switch (closed by its control parameter) in an RC charge
    _rc_through(ad, ev, "sw", elec.IdealSwitch(ev, name="sw", Ron=0.25, Roff=1e6, control=1.0))
    # ideal diode (forward) into R || C
    vs = elec.VoltageSource(ev, name="d_vs", v=5.0)
    d = elec.IdealDiode(ev, name="d", Vknee=0.7, Ron=0.5, Roff=1e9)
    rl, cl = elec.Resistor(ev, name="d_r", R=10.0), elec.Capacitor(ev, name="d_c", C=0.1, initial_voltage_fixed=True)
    g, vm = elec.Ground(ev, name="d_g"), elec.VoltageSensor(ev, name="d_vm")
    ad.connect(vs, "p", d, "p")
    ad.connect(d, "n", rl, "p")
    ad.connect(rl, "p", cl, "p")
    ad.connect(rl, "n", cl, "n")
    ad.connect(cl, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(vm, "p", cl, "p")
    ad.connect(vm, "n", g, "p")
    # transformer: 10 V on the primary, an R-L load on the secondary
    vs = elec.VoltageSource(ev, name="t_vs", v=10.0)
    tf = elec.IdealTransformer(ev, name="tf", n=2.0)
    ind = elec.Inductor(ev, name="t_l", L=0.5, initial_current=0.0, initial_current_fixed=True)
    rr = elec.Resistor(ev, name="t_r", R=2.0)
    cs = elec.CurrentSensor(ev, name="t_cs")
    cs1 = elec.CurrentSensor(ev, name="t_cs1")
    g1, g2 = elec.Ground(ev, name="t_g1"), elec.Ground(ev, name="t_g2")
    ad.connect(vs, "p", cs1, "p")
    ad.connect(cs1, "n", tf, "p1")
    ad.connect(tf, "n1", vs, "n")
    ad.connect(vs, "n", g1, "p")
    ad.connect(tf, "p2", cs, "p")
    ad.connect(cs, "n", ind, "p")
    ad.connect(ind, "n", rr, "p")
    ad.connect(rr, "n", tf, "n2")
    ad.connect(tf, "n2", g2, "p")
    # electrical Battery and the tabular cell, each discharged at a constant current
    for name, cell in (
        ("b", elec.Battery(ev, name="b", AH=2.0, OCV_soc=(0.0, 1.0), OCV_volts=(10.0, 15.0), R=0.05, Rp=0.02,
                           Cp=100.0, initial_soc=0.9, initial_soc_fixed=True)),
        ("tc", bat.BatteryCellTabular(ev, name="tc", capacity_Ah=0.01, soc_pts=(0.0, 0.5, 1.0),
                                      ocv_pts=(3.0, 3.6, 4.2), R0_pts=(0.05, 0.03, 0.02),
                                      R1_pts=(0.02, 0.01, 0.01), C1_pts=(200.0, 400.0, 500.0), initial_soc=0.6,
                                      initial_soc_fixed=True, initial_v_rc_fixed=True, enable_soc_port=True)),
    ):
        src = elec.CurrentSource(ev, name=f"{name}_cs", i=3.0)
        g, vm = elec.Ground(ev, name=f"{name}_g"), elec.VoltageSensor(ev, name=f"{name}_vm")
        ad.connect(src, "p", cell, "p")
        ad.connect(src, "n", cell, "n")
        ad.connect(g, "p", cell, "n")
        ad.connect(vm, "p", cell, "p")
        ad.connect(vm, "n", cell, "n")
    # radiation from a hot capacitor to a 300 K source
    hc = th.HeatCapacitor(ev, name="hc", C=50.0, initial_temperature=900.0, initial_temperature_fixed=True)
    rad = th.Radiation(ev, name="rad", Gr=0.5)
    amb = th.TemperatureSource(ev, name="amb", temperature=300.0)
    ts = th.TemperatureSensor(ev, name="ts", enable_port_b=False)
    ad.connect(hc, "port", rad, "port_a")
    ad.connect(rad, "port_b", amb, "port")
    ad.connect(ts, "port_a", hc, "port")
    # a clutch between two spinning inertias
    j1 = rot.Inertia(ev, name="j1", I=2.0, initial_velocity=10.0, initial_velocity_fixed=True)
    j2 = rot.Inertia(ev, name="j2", I=3.0, initial_velocity=0.0, initial_velocity_fixed=True)
    cl = rot.Clutch(ev, name="cl", k_clutch=1.5, enable_control_port=False, control=0.8)
    s1, s2 = rot.MotionSensor(ev, name="s1", enable_flange_b=False), rot.MotionSensor(ev, name="s2",
                                                                                       enable_flange_b=False)
    ad.connect(j1, "flange", cl, "flange_a")
    ad.connect(cl, "flange_b", j2, "flange")
    ad.connect(s1, "flange_a", j1, "flange")
    ad.connect(s2, "flange_a", j2, "flange")
    # planetary: torque on the sun (with inertia), ring fixed, carrier inertia (index 2: the inertias are tied)
    pg = rot.IdealPlanetary(ev, name="pg", r=3.0)
    ts_ = rot.TorqueSource(ev, name="pg_t", tau=2.0, enable_flange_b=False)
    js = rot.Inertia(ev, name="js", I=0.1, initial_velocity_fixed=True)
    jc = rot.Inertia(ev, name="jc", I=4.0)
    ring = rot.FixedAngle(ev, name="ring")
    sc = rot.MotionSensor(ev, name="sc", enable_flange_b=False)
    ad.connect(ts_, "flange", pg, "sun")
    ad.connect(js, "flange", pg, "sun")
    ad.connect(jc, "flange", pg, "carrier")
    ad.connect(ring, "flange", pg, "ring")
    ad.connect(sc, "flange_a", pg, "carrier")
    # lossy gear: a torque source drives an inertia through it
    gt = rot.TorqueSource(ev, name="g_t", tau=1.0, enable_flange_b=False)
    gear = rot.Gear(ev, name="gear", r=4.0, eff=0.9)
    jg = rot.Inertia(ev, name="jg", I=2.0, initial_velocity=0.0, initial_velocity_fixed=True)
    sg = rot.MotionSensor(ev, name="sg", enable_flange_b=False)
    ad.connect(gt, "flange", gear, "flange_a")
    ad.connect(gear, "flange_b", jg, "flange")
    ad.connect(sg, "flange_a", jg, "flange")
    return compile_block(ev, ad)


@pytest.mark.slow  # one block of many circuits: about 50 s on the loaded 2-core machine
def test_passive_components_against_closed_forms_and_scipy():
    block = _passive_block()
    outs = ["sw_vm_v", "d_vm_v", "t_cs_i", "t_cs1_i", "b_vm_v", "tc_vm_v", "tc_soc", "ts_T", "s1_velocity",
            "s2_velocity", "sc_velocity", "sg_velocity"]
    t, y = run(block, 4.0, outs)
    # switch: RC charge through R + Ron
    assert np.max(np.abs(y["sw_vm_v"] - (1 - np.exp(-t / 1.25)))) < 1e-6
    # ideal diode (forward above the knee): 0.1 V' = ((5 - V - 0.7)/0.5 + 0.7/1e9) - V/10
    a, b = 1 / 0.5 + 1 / 10.0, (5 - 0.7) / 0.5 + 0.7 / 1e9
    assert np.max(np.abs(y["d_vm_v"] - b / a * (1 - np.exp(-a * t / 0.1)))) < 1e-6
    # transformer: secondary 5 V into R-L; the primary current is the secondary's / n
    i2 = 5.0 / 2.0 * (1 - np.exp(-2.0 * t / 0.5))
    assert np.max(np.abs(y["t_cs_i"] - i2)) < 1e-6
    assert np.max(np.abs(y["t_cs1_i"] - i2 / 2.0)) < 1e-6
    # Battery: V = ocv(soc) - R I + Up, soc' = -I/(3600 AH), Cp Up' = -I - Up/Rp
    soc = 0.9 - 3.0 * t / 7200.0
    up = -3.0 * 0.02 * (1 - np.exp(-t / (0.02 * 100.0)))
    assert np.max(np.abs(y["b_vm_v"] - (10 + 5 * soc - 0.05 * 3.0 + up))) < 1e-6

    # tabular cell against SciPy on the same tables (np.interp)
    sp_, ocv, r0, r1, c1 = [0.0, 0.5, 1.0], [3.0, 3.6, 4.2], [0.05, 0.03, 0.02], [0.02, 0.01, 0.01], [200, 400, 500]

    def cell(_t, s):
        q, v = s
        return [-3.0 / 36.0, (-3.0 - v / np.interp(q, sp_, r1)) / np.interp(q, sp_, c1)]

    sol = solve_ivp(cell, (0, 4.0), [0.6, 0.0], method="Radau", rtol=1e-12, atol=1e-14, dense_output=True)
    q, v = sol.sol(t)
    assert np.max(np.abs(y["tc_soc"] - q)) < 1e-9
    assert np.max(np.abs(y["tc_vm_v"] - (np.interp(q, sp_, ocv) - 3.0 * np.interp(q, sp_, r0) + v))) < 1e-6
    assert y["tc_soc"][-1] < 0.5  # crossed a table breakpoint
    # radiation against SciPy
    sol = solve_ivp(lambda _t, T: [-0.5 * SIGMA * (T[0] ** 4 - 300.0 ** 4) / 50.0], (0, 4.0), [900.0],
                    method="Radau", rtol=1e-12, atol=1e-10, dense_output=True)
    assert np.max(np.abs(y["ts_T"] - sol.sol(t)[0])) < 1e-6
    # clutch: the speeds meet at the momentum-weighted mean with rate k u (1/J1 + 1/J2)
    rel = 10.0 * np.exp(-1.5 * 0.8 * (1 / 2.0 + 1 / 3.0) * t)
    w_mean = 2.0 * 10.0 / 5.0
    assert np.max(np.abs(y["s1_velocity"] - (w_mean + 3.0 / 5.0 * rel))) < 1e-6
    assert np.max(np.abs(y["s2_velocity"] - (w_mean - 2.0 / 5.0 * rel))) < 1e-6
    # planetary: (J_c + (1 + r)^2 J_s) w_c' = (1 + r) tau
    assert np.max(np.abs(y["sc_velocity"] - 4.0 * 2.0 * t / (4.0 + 16.0 * 0.1))) < 1e-6
    # lossy gear: J w_b' = r tau eff
    assert np.max(np.abs(y["sg_velocity"] - 4.0 * 1.0 * 0.9 * t / 2.0)) < 1e-6


@pytest.mark.slow  # about 25 s under load
def test_input_driven_components():
    ev, ad = EqnEnv(), AcausalDiagram()
    eng = rot.Engine(ev, name="eng", peak_trq_w=(0.0, 600.0), peak_trq_t=(60.0, 0.0))
    je = rot.Inertia(ev, name="je", I=0.5, initial_velocity=0.0, initial_velocity_fixed=True)
    se = rot.MotionSensor(ev, name="se", enable_flange_b=False)
    ad.connect(eng, "flange", je, "flange")
    ad.connect(se, "flange_a", je, "flange")
    sensors = {}
    for tag, peak in (("m1", (5.0, 5.0)), ("m2", (5.0, 0.0))):  # m2: 10 N m asked, the peak curve limits it
        vs = elec.VoltageSource(ev, name=f"{tag}_vs", v=48.0)
        cs = elec.CurrentSensor(ev, name=f"{tag}_cs")
        mot = elec.IntegratedMotor(ev, name=tag, J=0.2, peaktrq_spd=(0.0, 100.0), peaktrq_trq=peak, eff=0.9,
                                   initial_velocity_fixed=True)
        g, ms = elec.Ground(ev, name=f"{tag}_g"), rot.MotionSensor(ev, name=f"{tag}_ms", enable_flange_b=False)
        ad.connect(vs, "p", cs, "p")
        ad.connect(cs, "n", mot, "p")
        ad.connect(mot, "n", vs, "n")
        ad.connect(vs, "n", g, "p")
        ad.connect(ms, "flange_a", mot, "flange")
        sensors[tag] = (f"{tag}_cs_i", f"{tag}_ms_velocity")
    # pump between two 1 bar sources, returning through a pipe; a cylinder pushing a mass
    P0, rho = 1e5, 1000.0
    s_in, s_out = hyd.PressureSource(ev, name="s_in", pressure=P0), hyd.PressureSource(ev, name="s_out", pressure=P0)
    pump = hyd.Pump(ev, name="pump", dPmax=2e5, CoP=0.7)
    pipe, ms = hyd.Pipe(ev, name="pp", R=3e3), hyd.MassflowSensor(ev, name="pm")
    ad.connect(s_in, "port", pump, "port_a")
    ad.connect(pump, "port_b", ms, "port_a")
    ad.connect(ms, "port_b", pipe, "port_a")
    ad.connect(pipe, "port_b", s_out, "port")
    src = hyd.PressureSource(ev, name="cyl_p", pressure=2e5)
    cpipe = hyd.Pipe(ev, name="cyl_pipe", R=1e4)
    cyl = hyd.HydraulicActuatorLinear(ev, name="cyl", area=0.01, initial_position_B=0.0,
                                      initial_position_B_fixed=True)
    base, mass = tr.FixedPosition(ev, name="base"), tr.Mass(ev, name="mass", M=50.0, initial_velocity_fixed=True)
    xs = tr.MotionSensor(ev, name="xs", enable_flange_b=False)
    ad.connect(src, "port", cpipe, "port_a")
    ad.connect(cpipe, "port_b", cyl, "port")
    ad.connect(cyl, "flange_a", base, "flange")
    ad.connect(cyl, "flange_b", mass, "flange")
    ad.connect(xs, "flange_a", mass, "flange")
    plant = compile_block(ev, ad)
    assert {p.name for p in plant.input_ports} == {"eng_throttle", "m1_trq_req", "m2_trq_req", "pump_power"}
    builder = jx.DiagramBuilder()
    p = builder.add(plant)
    for port, value in (("eng_throttle", 1.0), ("m1_trq_req", 2.0), ("m2_trq_req", 10.0), ("pump_power", 50.0)):
        c = builder.add(Constant(value, name=f"c_{port}"))
        builder.connect(c.output_ports[0], p.get_input_port(port)[0])
    diagram = builder.build()
    names = ["se_velocity", *[n for pair in sensors.values() for n in pair], "pm_M", "xs_velocity"]
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.0),
                      recorded_signals={n: p.get_output_port(n) for n in names},
                      options=jx.SimulatorOptions(rtol=1e-11, atol=1e-12, max_major_step_length=0.05))
    t = np.asarray(res.time)
    y = {n: np.asarray(res.outputs[n]) for n in names}
    # engine: J w' = 60 - 0.1 w
    assert np.max(np.abs(y["se_velocity"] - 600.0 * (1 - np.exp(-0.1 * t / 0.5)))) < 1e-6
    # integrated motor below its peak: w = 2 t / J; supply current tau w / (eff V)
    w1 = 2.0 * t / 0.2
    assert np.max(np.abs(y["m1_ms_velocity"] - w1)) < 1e-6
    assert np.max(np.abs(y["m1_cs_i"] - 2.0 * w1 / (0.9 * 48.0))) < 1e-6
    # ... and limited by the peak curve 5 - 0.05 w
    w2 = 100.0 * (1 - np.exp(-0.05 * t / 0.2))
    assert np.max(np.abs(y["m2_ms_velocity"] - w2)) < 1e-6
    # pump on its linear curve against the pipe: M = 4 CoP W dPmax rho / (dPmax^2 + 4 CoP W R rho)
    k = 4 * 0.7 * 50.0
    assert np.max(np.abs(y["pm_M"] - k * 2e5 * rho / (2e5 ** 2 + k * 3e3 * rho))) < 1e-9
    # cylinder: m v' = A (P0 - R rho A v)
    v_inf, rate = 2e5 / (1e4 * rho * 0.01), 1e4 * rho * 0.01 ** 2 / 50.0
    assert np.max(np.abs(y["xs_velocity"] - v_inf * (1 - np.exp(-rate * t)))) < 1e-6


def test_new_component_parameter_errors():
    ev = EqnEnv()
    with pytest.raises(AcausalModelError, match=r"BatteryCellTabular 'c': every value of R1_pts must be positive"):
        bat.BatteryCellTabular(ev, name="c", R1_pts=(0.01, 0.0))
    with pytest.raises(AcausalModelError, match=r"BatteryCellTabular 'c2': soc_pts and C1_pts must be 1-D"):
        bat.BatteryCellTabular(ev, name="c2", C1_pts=(1.0, 2.0, 3.0))
    with pytest.raises(AcausalModelError, match=r"IntegratedMotor 'm': parameter eff=1.5 must be in \(0, 1\]"):
        elec.IntegratedMotor(ev, name="m", eff=1.5)
    with pytest.raises(AcausalModelError, match=r"Gear 'g': parameter r must not be 0"):
        rot.Gear(ev, name="g", r=0.0)
    with pytest.raises(AcausalModelError, match=r"Pump 'p': parameter dPmax=-1.0 must be positive"):
        hyd.Pump(ev, name="p", dPmax=-1.0)
    with pytest.raises(AcausalModelError, match=r"Engine 'e': peak_trq_w must be strictly increasing"):
        rot.Engine(ev, name="e", peak_trq_w=(0.0, 0.0), peak_trq_t=(1.0, 1.0))


def test_component_library_aliases_of_the_new_parts():
    from jaxonomy.acausal import component_library as cl
    from jaxonomy.acausal import fluid as fl

    assert cl.Clutch is rot.Clutch and cl.IdealPlanetary is rot.IdealPlanetary and cl.Engine is rot.Engine
    assert cl.FluidClosedVolume is fl.ClosedVolume and cl.FluidProperties is fl.FluidProperties
    assert cl.MassflowSource is hyd.MassflowSource and cl.FluidMassflowSource is fl.MassflowSource
    assert cl.BatteryCellTabular is bat.BatteryCellTabular and cl.IntegratedMotor is elec.IntegratedMotor


def test_gear_loss_table_against_the_closed_form():
    # J w' = r T eff - (c0 + c1 w) for w > 0
    r, T, eff, J, c0, c1 = 3.0, 2.0, 0.8, 0.5, 0.4, 0.05
    ev, ad = EqnEnv(), AcausalDiagram()
    src = rot.TorqueSource(ev, name="t", tau=T, enable_flange_b=False)
    gear = rot.Gear(ev, name="gear", r=r, eff=eff, spd_pts=(0.0, 1000.0), trq_pts=(c0, c0 + 1000.0 * c1))
    j = rot.Inertia(ev, name="j", I=J, initial_velocity=0.0, initial_velocity_fixed=True)
    s = rot.MotionSensor(ev, name="s", enable_flange_b=False)
    ad.connect(src, "flange", gear, "flange_a")
    ad.connect(gear, "flange_b", j, "flange")
    ad.connect(s, "flange_a", j, "flange")
    t, y = run(compile_block(ev, ad), 5.0, ["s_velocity"])
    w = (r * T * eff - c0) / c1 * (1 - np.exp(-c1 * t / J))
    assert np.max(np.abs(y["s_velocity"] - w)) < 1e-6
    with pytest.raises(AcausalModelError, match=r"Gear 'g2': give both spd_pts and trq_pts"):
        rot.Gear(ev, name="g2", spd_pts=(0.0, 1.0))
