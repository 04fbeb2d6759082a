"""Acausal networks in the model spec (what the MCP server builds): the `AcausalModel` catalog
block, a DC motor under PI speed control written as JSON, and errors naming component and port."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx
from jaxonomy.acausal import AcausalModelError, component_types, describe_component
from jaxonomy.library import catalog
from jaxonomy.models.build import ModelSpecError, build_diagram, find_output_port, find_system
from jaxonomy.models.spec import ModelSpec

MOTOR = {
    "components": [
        {"type": "electrical.VoltageSource", "name": "vs", "parameters": {"enable_voltage_port": True}},
        {"type": "electrical.Ground", "name": "g"},
        {"type": "electrical.DCMotorSimple", "name": "motor",
         "parameters": {"R": 1.0, "Kt": 0.1, "Ke": 0.1, "J": 0.01, "B": 0.001}},
        {"type": "rotational.Inertia", "name": "load", "parameters": {"I": 0.02}},
        {"type": "rotational.MotionSensor", "name": "speed", "parameters": {"enable_flange_b": False}},
    ],
    "connections": [["vs.p", "motor.p"], ["motor.n", "vs.n"], ["vs.n", "g.p"], ["motor.flange", "load.flange"],
                    ["speed.flange_a", "load.flange"]],
}


def _spec(acausal=MOTOR):
    return ModelSpec.model_validate({
        "name": "servo",
        "blocks": [
            {"type": "AcausalModel", "name": "plant", "parameters": acausal},
            {"type": "Constant", "name": "ref", "parameters": {"value": 10.0}},
            {"type": "Adder", "name": "err", "parameters": {"n_in": 2, "operators": "+-"}},
            {"type": "Gain", "name": "kp", "parameters": {"gain": 2.0}},
            {"type": "Gain", "name": "ki", "parameters": {"gain": 5.0}},
            {"type": "Integrator", "name": "integ", "parameters": {"initial_state": 0.0}},
            {"type": "Adder", "name": "u", "parameters": {"n_in": 2}},
        ],
        "connections": [
            {"source": "ref.0", "target": "err.0"}, {"source": "plant.speed_velocity", "target": "err.1"},
            {"source": "err.0", "target": "kp.0"}, {"source": "err.0", "target": "ki.0"},
            {"source": "ki.0", "target": "integ.0"}, {"source": "kp.0", "target": "u.0"},
            {"source": "integ.0", "target": "u.1"}, {"source": "u.0", "target": "plant.vs_v"},
        ],
    })


def test_acausal_block_is_in_the_catalog_with_its_components():
    info = catalog("acausal")["AcausalModel"]
    assert {p.name for p in info.parameters} == {"components", "connections", "scale"}
    types = component_types()
    assert {"electrical.Resistor", "rotational.Inertia", "thermal.HeatCapacitor", "battery.BatteryCellECM",
            "hydraulic.Pipe"} <= set(types)
    d = describe_component("rotational.MotionSensor")
    assert d["ports"] == {"flange_a": "rotational", "flange_b": "rotational"} and d["outputs"] == ["velocity"]


def test_dc_motor_with_pi_speed_controller_from_a_model_spec():
    diagram = build_diagram(_spec())
    ctx = diagram.create_context()
    assert float(ctx.parameters["plant.motor_R"]) == 1.0  # component parameters are model parameters
    res = jx.simulate(diagram, ctx, (0.0, 8.0), recorded_signals={"w": find_output_port(diagram,
                                                                                          "plant.speed_velocity")},
                      options=jx.SimulatorOptions(rtol=1e-9, atol=1e-11))
    J, B, R, Kt, Ke = 0.03, 0.001, 1.0, 0.1, 0.1

    def rhs(t, s):
        om, integ = s
        e = 10.0 - om
        return [(Kt * (2.0 * e + integ - Ke * om) / R - B * om) / J, 5.0 * e]

    ref = solve_ivp(rhs, (0, 8.0), [0.0, 0.0], rtol=1e-11, atol=1e-12, dense_output=True)
    np.testing.assert_allclose(np.asarray(res.outputs["w"]), ref.sol(np.asarray(res.time))[0], atol=1e-5)


@pytest.mark.parametrize("edit, match", [
    (lambda m: m["connections"].append(["load.shaft", "g.p"]), r"Inertia 'load' has no port 'shaft'; its ports are "
                                                               r"\['flange'\]"),
    (lambda m: m["connections"].pop(), r"MotionSensor 'speed': port 'flange_a' is not connected"),
    (lambda m: m["components"].append({"type": "electrical.Resistr", "name": "r"}),
     r"unknown component type 'electrical.Resistr'; closest: electrical.Resistor"),
    (lambda m: m["components"][3]["parameters"].update(I=-1.0), r"Inertia 'load': parameter I=-1.0 must be "
                                                                r"positive"),
    (lambda m: m["components"][3]["parameters"].update(mass=1.0), r"Inertia 'load' has no parameter 'mass'"),
])
def test_model_spec_errors_name_component_and_port(edit, match):
    acausal = {"components": [dict(c, parameters=dict(c.get("parameters", {}))) for c in MOTOR["components"]],
               "connections": [list(c) for c in MOTOR["connections"]]}
    edit(acausal)
    with pytest.raises((ModelSpecError, AcausalModelError), match=match):
        build_diagram(_spec(acausal))


def test_scale_true_over_the_model_spec():
    """`"scale": true` in an AcausalModel's parameters compiles it scaled (AcausalCompiler(scale=True)):
    the R = 1 MOhm, C = 1 nF, L = 1 mH circuit keeps its micro-amp current at atol = 1e-6."""
    from .test_scaling import I_PEAK, T_END, _closed_form

    rlc = {
        "components": [
            {"type": "electrical.VoltageSource", "name": "vs", "parameters": {"v": 1.0}},
            {"type": "electrical.Resistor", "name": "r", "parameters": {"R": 1e6}},
            {"type": "electrical.Inductor", "name": "l",
             "parameters": {"L": 1e-3, "initial_current": 0.0, "initial_current_fixed": True}},
            {"type": "electrical.Capacitor", "name": "c",
             "parameters": {"C": 1e-9, "initial_voltage": 0.0, "initial_voltage_fixed": True}},
            {"type": "electrical.Ground", "name": "g"},
            {"type": "electrical.CurrentSensor", "name": "cs"},
        ],
        "connections": [["vs.n", "g.p"], ["vs.p", "r.p"], ["c.n", "g.p"], ["l.n", "c.p"], ["r.n", "cs.p"],
                        ["cs.n", "l.p"]],
    }
    for scale in (True, False):
        spec = ModelSpec.model_validate({"name": "rlc", "blocks": [
            {"type": "AcausalModel", "name": "plant", "parameters": {**rlc, "scale": scale}}], "connections": []})
        diagram = build_diagram(spec)
        plant = find_system(diagram, "plant")
        assert (plant.state_scale is not None) == scale
        res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END),
                          recorded_signals={"i": find_output_port(diagram, "plant.cs_i")},
                          options=jx.SimulatorOptions(rtol=1e-6, atol=1e-6, ode_solver_method="bdf"))
        err = np.max(np.abs(np.asarray(res.outputs["i"]) - _closed_form(np.asarray(res.time))[0]))
        if scale:
            assert err < 1e-4 * I_PEAK
        else:
            assert err > 1e-2 * I_PEAK  # unscaled, the error test ignores the micro-amp current
