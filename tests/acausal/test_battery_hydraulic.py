"""Battery cells, modules and packs, and hydraulics, against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from jaxonomy.acausal import AcausalDiagram, AcausalModelError, EqnEnv
from jaxonomy.acausal import battery as bat
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import hydraulic as hyd

from .helpers import compile_block, run

R0, R1, C1, CAP, SOC0, ID = 0.02, 0.01, 500.0, 2.0, 0.8, 4.0


def _cell(ev, name):
    return bat.BatteryCellECM(ev, name=name, R0=R0, R1=R1, C1=C1, capacity_Ah=CAP, ocv_soc=(0.0, 1.0),
                              ocv_volts=(3.0, 4.2), initial_soc=SOC0, initial_soc_fixed=True,
                              initial_v_rc_fixed=True)


def _cell_voltage(t):
    soc = SOC0 - ID * t / (3600 * CAP)
    v_rc = -ID * R1 * (1 - np.exp(-t / (R1 * C1)))
    return 3.0 + 1.2 * soc - R0 * ID + v_rc


def _discharge(ad, ev, p_comp, n_comp, t_end):
    cs, g, vm = elec.CurrentSource(ev, name="cs", i=ID), elec.Ground(ev, name="g"), elec.VoltageSensor(ev, name="vm")
    ad.connect(cs, "p", p_comp, "p")  # the source draws ID out of the positive pin
    ad.connect(cs, "n", n_comp, "n")
    ad.connect(g, "p", n_comp, "n")
    ad.connect(vm, "p", p_comp, "p")
    ad.connect(vm, "n", n_comp, "n")
    return run(compile_block(ev, ad), t_end, ["vm_v"])


def test_ecm_cell_constant_current_discharge():
    ev, ad = EqnEnv(), AcausalDiagram()
    cell = _cell(ev, "cell")
    t, y = _discharge(ad, ev, cell, cell, 20.0)
    assert np.max(np.abs(y["vm_v"] - _cell_voltage(t))) < 1e-6


def test_battery_pack_of_modules_in_series():
    ev, ad = EqnEnv(), AcausalDiagram()
    pack = bat.battery_pack(ev, ad, n_modules=2, n_cells_per_module=2, cell_factory=_cell, name="pack")
    assert [c.name for c in pack.cells] == ["pack_m0_cell0", "pack_m0_cell1", "pack_m1_cell0", "pack_m1_cell1"]
    t, y = _discharge(ad, ev, pack.p_comp, pack.n_comp, 10.0)
    assert np.max(np.abs(y["vm_v"] - 4 * _cell_voltage(t))) < 1e-6


def test_battery_errors():
    ev = EqnEnv()
    with pytest.raises(AcausalModelError, match=r"BatteryCellECM 'c': ocv_soc must be strictly increasing"):
        bat.BatteryCellECM(ev, name="c", ocv_soc=(0.0, 0.5, 0.4), ocv_volts=(3.0, 3.5, 4.0))
    with pytest.raises(AcausalModelError, match=r"battery_module 'm': n_cells=0 must be a positive integer"):
        bat.battery_module(ev, AcausalDiagram(), 0, name="m")


def test_accumulator_charging_through_a_pipe():
    P0, R, area, k = 5e5, 2.0, 0.1, 100.0
    ev, ad = EqnEnv(), AcausalDiagram()
    src = hyd.PressureSource(ev, name="src", pressure=P0)
    pipe = hyd.Pipe(ev, name="pipe", R=R)
    acc = hyd.Accumulator(ev, name="acc", initial_pressure=0.0, initial_pressure_fixed=True, area=area, k=k,
                          fluid=hyd.HydraulicProperties("water"))
    ps, ms = hyd.PressureSensor(ev, name="ps"), hyd.MassflowSensor(ev, name="ms")
    ad.connect(src, "port", pipe, "port_a")
    ad.connect(pipe, "port_b", ms, "port_a")
    ad.connect(ms, "port_b", acc, "port")
    ad.connect(ps, "port", acc, "port")
    t, y = run(compile_block(ev, ad), 1.0, ["ps_P", "ms_M"])
    tau = R * 1000.0 * area ** 2 / k
    assert np.max(np.abs(y["ps_P"] / P0 - (1 - np.exp(-t / tau)))) < 1e-9
    assert np.max(np.abs(y["ms_M"] - P0 / R * np.exp(-t / tau))) < 1e-6 * P0 / R
    with pytest.raises(AcausalModelError, match=r"unknown fluid 'mercury'"):
        hyd.HydraulicProperties("mercury")
