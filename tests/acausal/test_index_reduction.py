"""Higher-index models: index reduction finds dummy derivatives, the solution keeps the
constraint and matches the reduced model."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, Component, EqnEnv
from jaxonomy.acausal import electrical as elec

from .helpers import run


def test_two_capacitors_in_parallel_index_two():
    R, C1, C2, V = 1.0, 0.3, 0.7, 2.0
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=V), elec.Resistor(ev, name="r", R=R)
    c1 = elec.Capacitor(ev, name="c1", C=C1, initial_voltage=0.0, initial_voltage_fixed=True)
    c2 = elec.Capacitor(ev, name="c2", C=C2, initial_voltage=0.0)
    g = elec.Ground(ev, name="g")
    v1, v2 = elec.VoltageSensor(ev, name="v1"), elec.VoltageSensor(ev, name="v2")
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c1, "p")
    ad.connect(c1, "p", c2, "p")
    ad.connect(c1, "n", c2, "n")
    ad.connect(c2, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    for s, c in ((v1, c1), (v2, c2)):
        ad.connect(s, "p", c, "p")
        ad.connect(s, "n", c, "n")
    compiler = AcausalCompiler(ev, ad)
    block = compiler(name="par")
    assert compiler.n_differentiated >= 1
    assert "der_c2_V" in {d.name for d in compiler.dummy_derivatives}  # c1's voltage is fixed: it stays a state
    layout = dict(block.continuous_state_layout())
    assert layout["c1_V"] == "differential" and "c2_V" not in [n for n, k in layout.items() if k == "differential"]
    t, y = run(block, 3.0, ["v1_v", "v2_v"], method="bdf", rtol=1e-10, atol=1e-12)
    ref = V * (1 - np.exp(-t / (R * (C1 + C2))))  # the reduced model: one capacitor C1 + C2
    assert np.max(np.abs(y["v1_v"] - y["v2_v"])) < 1e-8
    assert np.max(np.abs(y["v1_v"] - ref)) < 1e-6


class CartesianPendulum(Component):
    """A point mass on a rigid rod of length L: x'' = -lam x, y'' = -lam y - g, x^2 + y^2 = L^2."""

    def __init__(self, ev, name, L, g, theta0):
        super().__init__(ev, name)
        Lp = self.declare_parameter("L", L, positive=True)
        gp = self.declare_parameter("g", g, positive=True)
        x = self.declare_variable("x", L * np.sin(theta0), True)
        y = self.declare_variable("y", -L * np.cos(theta0))
        vx = self.declare_variable("vx", 0.0, True)
        vy = self.declare_variable("vy", 0.0)
        lam = self.declare_variable("lam")
        self.add_eqs(sp.Eq(vx, self.der(x)), sp.Eq(vy, self.der(y)), sp.Eq(self.der(vx), -lam * x),
                     sp.Eq(self.der(vy), -lam * y - gp), sp.Eq(x ** 2 + y ** 2, Lp ** 2))
        self.declare_output("x", x)
        self.declare_output("y", y)


def test_cartesian_pendulum_index_three():
    L, g, th0 = 1.0, 9.81, 0.5
    ev = EqnEnv()
    pend = CartesianPendulum(ev, "pend", L, g, th0)
    compiler = AcausalCompiler(ev, AcausalDiagram(comp_list=[pend]))
    block = compiler(name="pendulum")
    assert compiler.n_differentiated >= 2  # the constraint twice (index 3)
    assert len(compiler.dummy_derivatives) == 2
    t, y = run(block, 2.0, ["pend_x", "pend_y"], method="bdf", rtol=1e-10, atol=1e-12)
    drift = np.max(np.abs(y["pend_x"] ** 2 + y["pend_y"] ** 2 - L ** 2))
    assert drift < 1e-8
    ref = solve_ivp(lambda _t, s: [s[1], -g / L * np.sin(s[0])], (0, 2.0), [th0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=True)
    theta = ref.sol(t)[0]
    err = max(np.max(np.abs(y["pend_x"] - L * np.sin(theta))), np.max(np.abs(y["pend_y"] + L * np.cos(theta))))
    assert err < 1e-6, err


def test_inductor_in_series_with_current_source():
    # Index 2 as written; the source's constant current replaces the inductor's (constant elimination),
    # so no differentiation is needed. (With the current from an input port it would need the input's
    # derivative: test_seed_and_errors checks that error.)
    I0, L, R = 0.5, 2.0, 3.0
    ev, ad = EqnEnv(), AcausalDiagram()
    cs = elec.CurrentSource(ev, name="cs", i=I0)
    ind = elec.Inductor(ev, name="l", L=L, initial_current=0.0)  # weak: the source sets the current
    r, g = elec.Resistor(ev, name="r", R=R), elec.Ground(ev, name="g")
    vm = elec.VoltageSensor(ev, name="vm")
    ad.connect(cs, "p", ind, "p")
    ad.connect(ind, "n", r, "p")
    ad.connect(r, "n", cs, "n")
    ad.connect(g, "p", cs, "n")
    ad.connect(vm, "p", r, "p")
    ad.connect(vm, "n", r, "n")
    with pytest.warns(UserWarning, match=r"Inductor 'l': the initial value I=0.0 \(not fixed\)"):
        block = AcausalCompiler(ev, ad)(name="li")
    assert block.continuous_state_layout() == []
    t, y = run(block, 1.0, ["vm_v"])
    np.testing.assert_allclose(y["vm_v"], -I0 * R, rtol=1e-12)  # the source drives current into r at n


def test_verbose_stages_and_condition_number_threshold(capsys):
    ev, ad = EqnEnv(), AcausalDiagram(name="par")
    vs, r = elec.VoltageSource(ev, name="vs", v=1.0), elec.Resistor(ev, name="r", R=1.0)
    c1 = elec.Capacitor(ev, name="c1", C=1e-3, initial_voltage_fixed=True)
    c2 = elec.Capacitor(ev, name="c2", C=1.0)
    g = elec.Ground(ev, name="g")
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c1, "p")
    ad.connect(c1, "p", c2, "p")
    ad.connect(c1, "n", c2, "n")
    ad.connect(c2, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    compiler = AcausalCompiler(ev, ad, verbose=True, condition_number_threshold=0.5)
    pattern = r"pivot on .*der_c2_V has condition number .*\(above condition_number_threshold=0.5\)"
    with pytest.warns(UserWarning, match=pattern):
        compiler.index_reduction()
    err = capsys.readouterr().err
    assert "[acausal par] pantelides:" in err and "dummy derivatives: [" in err and "'der_c2_V'" in err
    assert "algebraic rows" in err
    quiet = AcausalCompiler(EqnEnv(), AcausalDiagram())
    assert quiet.verbose is False


def test_consistent_initial_state_for_new_parameters():
    ev = EqnEnv()
    pend = CartesianPendulum(ev, "pend", 1.0, 9.81, 0.5)
    block = AcausalCompiler(ev, AcausalDiagram(comp_list=[pend]))(name="pendulum")
    names = [n for n, _ in block.continuous_state_layout()]
    z = block.consistent_initial_state({"pendulum.pend_L": 1.5})
    x, y = z[names.index("pend_x")], z[names.index("pend_y")]
    assert x == pytest.approx(np.sin(0.5), abs=1e-12)  # the fixed initial value holds
    assert x ** 2 + y ** 2 == pytest.approx(1.5 ** 2, abs=1e-10) and y < 0  # the rod of the new length
    assert np.allclose(block.consistent_initial_state(), block.z0, atol=1e-12)
    with pytest.raises(Exception, match=r"no parameter 'pend_Q'"):
        block.consistent_initial_state({"pend_Q": 1.0})
