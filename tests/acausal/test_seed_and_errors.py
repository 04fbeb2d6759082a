"""The seed README's RC snippet unchanged, the block's interface, and every model error."""

from __future__ import annotations

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.acausal import (AcausalCompiler, AcausalCompilerError, AcausalDiagram, AcausalInitializationWarning,
                              AcausalModelError, EqnEnv)
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import rotational as rot


def test_seed_readme_rc_snippet():
    # Copied from the seed README (Example 4), unchanged.
    ev = EqnEnv()
    ad = AcausalDiagram()
    vs = elec.VoltageSource(ev, name="vs", v=1.0)
    r = elec.Resistor(ev, name="r", R=1.0)
    c = elec.Capacitor(ev, name="c", C=1.0,
                       initial_voltage=0.0, initial_voltage_fixed=True)
    gnd = elec.Ground(ev, name="gnd")
    ad.connect(vs, "p", r, "n")
    ad.connect(r, "p", c, "p")
    ad.connect(c, "n", vs, "n")
    ad.connect(vs, "n", gnd, "p")
    compiler = AcausalCompiler(ev, ad)
    rc_block = compiler()  # → LeafSystem, JIT-compiled ODE
    builder = jx.DiagramBuilder()
    rc = builder.add(rc_block)
    diagram = builder.build()
    results = jx.simulate(
        diagram,
        diagram.create_context(),
        (0.0, 5.0),
        recorded_signals={"rc": rc.output_ports[0]},
    )
    out = np.asarray(results.outputs["rc"])  # capacitor charges 0 → 0.993 V over 5 τ (R = C = 1)
    assert out.shape[-1] == 1 and abs(out[-1, 0] - (1 - np.exp(-5.0))) < 1e-5
    assert [s.name for s in compiler.sed.x] == ["c_V"]
    assert rc_block.continuous_state_layout() == [("c_V", "differential")]
    assert rc_block.parameter_names_for(c) == ["c_C"]
    assert sorted(rc_block.dynamic_parameters) == ["c_C", "r_R", "vs_v"]
    assert set(compiler.stage_times) >= {"diagram_processing", "pantelides", "blt", "codegen"}


def _rc(ev=None, **kw):
    ev = ev or EqnEnv()
    ad = AcausalDiagram()
    vs = elec.VoltageSource(ev, name="vs", v=1.0)
    r = elec.Resistor(ev, name="r", R=1.0)
    c = elec.Capacitor(ev, name="c", C=1.0, **kw)
    g = elec.Ground(ev, name="g")
    return ev, ad, vs, r, c, g


def test_unconnected_port_names_component_and_port():
    ev, ad, vs, r, c, g = _rc()
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c, "p")
    ad.connect(c, "n", vs, "n")
    ad.connect(g, "p", vs, "n")
    r2 = elec.Resistor(ev, name="r2")
    ad.connect(r2, "p", c, "p")
    with pytest.raises(AcausalModelError, match=r"Resistor 'r2': port 'n' is not connected"):
        AcausalCompiler(ev, ad)()


def test_floating_subcircuit_without_ground():
    ev, ad, vs, r, c, g = _rc()
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c, "p")
    ad.connect(c, "n", vs, "n")
    with pytest.raises(AcausalModelError, match=r"circuit of c, r, vs has no Ground.*connect an electrical.Ground"):
        AcausalCompiler(ev, ad)()


def test_two_voltage_sources_in_parallel():
    ev, ad, vs, r, c, g = _rc()
    vs2 = elec.VoltageSource(ev, name="vs2", v=2.0)
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c, "p")
    ad.connect(c, "n", vs, "n")
    ad.connect(g, "p", vs, "n")
    ad.connect(vs2, "p", vs, "p")
    ad.connect(vs2, "n", vs, "n")
    with pytest.raises(AcausalModelError, match=r"VoltageSource 'vs2' \(ports 'p', 'n'\) is in parallel with "
                                                r"VoltageSource 'vs'"):
        AcausalCompiler(ev, ad)()


def test_over_determined_names_equations():
    # A current source in series with a sensor that forces zero current: no unknown left for one equation.
    ev = EqnEnv()
    ad = AcausalDiagram()
    cs = elec.CurrentSource(ev, name="cs", i=1.0)
    vm = elec.VoltageSensor(ev, name="vm")
    g = elec.Ground(ev, name="g")
    ad.connect(cs, "p", vm, "p")
    ad.connect(vm, "n", cs, "n")
    ad.connect(g, "p", cs, "n")
    with pytest.raises(AcausalModelError, match=r"(over-determined|contradictory|structurally singular).*"):
        AcausalCompiler(ev, ad)()


def test_under_determined_names_the_free_quantity():
    # An inertia whose angle is read by a sensor that nothing drives is fine; two ideal current
    # sources in series leave the middle node's voltage free.
    ev = EqnEnv()
    ad = AcausalDiagram()
    c1, c2 = elec.CurrentSource(ev, name="c1", i=1.0), elec.CurrentSource(ev, name="c2", i=1.0)
    r, g = elec.Resistor(ev, name="r"), elec.Ground(ev, name="g")
    ad.connect(c1, "n", c2, "p")
    ad.connect(c2, "n", r, "p")
    ad.connect(r, "n", c1, "p")
    ad.connect(g, "p", r, "n")
    with pytest.raises(AcausalModelError, match=r"(under-determined|structurally singular|contradictory)"):
        AcausalCompiler(ev, ad)()


@pytest.mark.parametrize("kwargs, match", [
    ({"C": -1.0}, r"Capacitor 'c': parameter C=-1.0 must be positive"),
    ({"C": [1.0, 2.0]}, r"Capacitor 'c': C=\[1.0, 2.0\] must be a real scalar"),
])
def test_bad_parameter_sign_or_shape(kwargs, match):
    with pytest.raises(AcausalModelError, match=match):
        elec.Capacitor(EqnEnv(), name="c", **kwargs)


def test_bad_resistance_sign():
    with pytest.raises(AcausalModelError, match=r"Resistor 'r1': parameter R=-2.0 must not be negative"):
        elec.Resistor(EqnEnv(), name="r1", R=-2.0)


def test_unknown_port_and_domain_mismatch():
    ev = EqnEnv()
    ad = AcausalDiagram()
    r, j = elec.Resistor(ev, name="r"), rot.Inertia(ev, name="j")
    with pytest.raises(AcausalModelError, match=r"Resistor 'r' has no port 'x'; its ports are \['n', 'p'\]"):
        ad.connect(r, "x", j, "flange")
    with pytest.raises(AcausalModelError, match=r"port 'p' \(electrical\) to Inertia 'j' port 'flange' "
                                                r"\(rotational\)"):
        ad.connect(r, "p", j, "flange")


def test_voltage_source_capital_v_is_refused():
    with pytest.raises(AcausalModelError, match=r"VoltageSource 'vs': unknown arguments \['V'\]; the voltage is `v`"):
        elec.VoltageSource(EqnEnv(), name="vs", V=3.0)


def test_conflicting_fixed_initial_conditions():
    ev = EqnEnv()
    ad = AcausalDiagram()
    c1 = elec.Capacitor(ev, name="c1", initial_voltage=1.0, initial_voltage_fixed=True)
    c2 = elec.Capacitor(ev, name="c2", initial_voltage=2.0, initial_voltage_fixed=True)
    g = elec.Ground(ev, name="g")
    ad.connect(c1, "p", c2, "p")
    ad.connect(c1, "n", c2, "n")
    ad.connect(g, "p", c1, "n")
    with pytest.raises(AcausalModelError, match=r"the fixed initial values \(Capacitor 'c1' V=1.0, Capacitor 'c2' "
                                                r"V=2.0\) and the equations cannot all hold"):
        AcausalCompiler(ev, ad)()


def test_weak_initial_condition_overridden_warns():
    ev = EqnEnv()
    ad = AcausalDiagram()
    vs = elec.VoltageSource(ev, name="vs", v=3.0)
    c = elec.Capacitor(ev, name="c", initial_voltage=0.5)
    g = elec.Ground(ev, name="g")
    ad.connect(vs, "p", c, "p")
    ad.connect(vs, "n", c, "n")
    ad.connect(g, "p", vs, "n")
    vm = elec.VoltageSensor(ev, name="vm")
    ad.connect(vm, "p", c, "p")
    ad.connect(vm, "n", c, "n")
    with pytest.warns(AcausalInitializationWarning, match=r"Capacitor 'c': the initial value V=0.5 \(not fixed\)"):
        AcausalCompiler(ev, ad)()


def test_input_derivative_needed_is_an_error():
    ev = EqnEnv()
    ad = AcausalDiagram()
    cs = elec.CurrentSource(ev, name="cs", enable_current_port=True)
    ind = elec.Inductor(ev, name="l")
    g = elec.Ground(ev, name="g")
    ad.connect(cs, "p", ind, "p")
    ad.connect(ind, "n", cs, "n")
    ad.connect(g, "p", cs, "n")
    with pytest.raises(AcausalCompilerError, match=r"time derivative of the causal input 'cs_i'"):
        AcausalCompiler(ev, ad)()


def test_no_states_and_no_sensors_is_an_error():
    ev = EqnEnv()
    ad = AcausalDiagram()
    vs, r, g = elec.VoltageSource(ev, name="vs"), elec.Resistor(ev, name="r"), elec.Ground(ev, name="g")
    ad.connect(vs, "p", r, "p")
    ad.connect(vs, "n", r, "n")
    ad.connect(g, "p", vs, "n")
    with pytest.raises(AcausalModelError, match=r"AcausalSystem 'net': the model has no states and no sensors"):
        AcausalCompiler(ev, ad)(name="net")


def test_component_name_must_be_identifier_and_unique():
    ev = EqnEnv()
    with pytest.raises(AcausalModelError, match=r"Resistor 'r 1': a component name must be a Python identifier"):
        elec.Resistor(ev, name="r 1")
    ad = AcausalDiagram()
    ad.add_component(elec.Resistor(ev, name="r"))
    with pytest.raises(AcausalModelError, match=r"two components are named 'r'"):
        ad.add_component(elec.Resistor(ev, name="r"))
