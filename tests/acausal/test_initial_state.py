"""The consistent initial state follows the parameters inside JAX (`block.solve_initial_state`,
`block.with_consistent_initial_state`, `block.initial_states_for`): a new value needs no new
compile, `jax.grad` sees the initial state's dependence on it, `simulate_batch` sweeps it. Each
checked against a fresh compile at that value (whose initial state the host solves), and the
linear circuit against its closed form."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import jaxonomy as jx
from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, AcausalModelError, EqnEnv
from jaxonomy.acausal import electrical as elec
from jaxonomy.simulation.simulator import compile_count

from .helpers import series_loop

V_SRC, I0, CAP = 1.0, 0.2, 0.5


class _StartCurrentResistor(elec.ElecTwoPin):
    """A resistor whose initial current is fixed: the capacitor it charges starts at v - R i0."""

    def __init__(self, ev, name=None, R=1.0, i0=I0):
        super().__init__(ev, name, I_ic=i0, I_ic_fixed=True)
        r = self.declare_parameter("R", R, nonnegative=True)
        self.add_eqs(sp.Eq(self.V, r * self.I))


def _rc_fixed_current(R=1.0, scale=False):
    """A 1 V source through R into C = 0.5 whose weak initial voltage 0 the fixed initial current
    overrides: V(0) = 1 - R i0, V(t) = 1 - R i0 exp(-t / (R C))."""
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=V_SRC), _StartCurrentResistor(ev, name="r1", R=R)
    c = elec.Capacitor(ev, name="c1", C=CAP, initial_voltage=0.0)
    g, vm = elec.Ground(ev, name="g"), elec.VoltageSensor(ev, name="vm")
    series_loop(ad, vs, [r, c], g, vm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the weak initial voltage is overridden (warned)
        return AcausalCompiler(ev, ad, scale=scale)(name="rc")


def _closed_form(R, t):
    return V_SRC - R * I0 * np.exp(-t / (R * CAP))


def _diode_circuit(R=10.0):
    """2 V through R and a Shockley diode into C || RL (C fixed at 0 V): the diode's current and
    voltages stay implicit (algebraic rows), their initial values depend on R."""
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, rs = elec.VoltageSource(ev, name="vs", v=2.0), elec.Resistor(ev, name="rs", R=R)
    d = elec.Diode(ev, name="d", Ids=1e-6, Rp=1e8, Vt=0.04)
    c = elec.Capacitor(ev, name="c", C=1e-5, initial_voltage=0.0, initial_voltage_fixed=True)
    rl, g, cs = elec.Resistor(ev, name="rl", R=1000.0), elec.Ground(ev, name="g"), elec.CurrentSensor(ev, name="cs")
    ad.connect(vs, "p", rs, "p")
    ad.connect(rs, "n", cs, "p")
    ad.connect(cs, "n", d, "p")
    ad.connect(d, "n", c, "p")
    ad.connect(c, "p", rl, "p")
    ad.connect(c, "n", rl, "n")
    ad.connect(rl, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    return AcausalCompiler(ev, ad)(name="dio")


def test_jax_solve_matches_the_host_solve_and_compiles_once():
    dio = _diode_circuit()
    assert any(kind == "algebraic" for _, kind in dio.continuous_state_layout())
    solver = dio._model.initial_solver
    assert solver.depends_on_parameters
    for R in (10.0, 20.0, 5.0, 2.0):
        host = dio.consistent_initial_state({"rs_R": R})
        np.testing.assert_allclose(np.asarray(dio.solve_initial_state({"dio.rs_R": R})), host, rtol=1e-12, atol=1e-14)
    assert solver.compiled_count() == 1
    values = jnp.array([5.0, 20.0])
    batch = np.asarray(jax.vmap(lambda r: dio.solve_initial_state({"rs_R": r}))(values))
    for row, R in zip(batch, values):
        np.testing.assert_allclose(row, dio.consistent_initial_state({"rs_R": float(R)}), rtol=1e-12, atol=1e-14)
    # the diode current's sensitivity to R against central differences of the host solve
    k = dio.state_index("cs_I")
    grad = float(jax.grad(lambda r: dio.solve_initial_state({"rs_R": r})[k])(20.0))
    eps = 1e-4
    fd = (dio.consistent_initial_state({"rs_R": 20.0 + eps})[k]
          - dio.consistent_initial_state({"rs_R": 20.0 - eps})[k]) / (2 * eps)
    assert grad == pytest.approx(fd, rel=1e-6)

    rc = _rc_fixed_current()
    for R in (1.0, 3.0):
        assert float(rc.solve_initial_state({"r1_R": R})[0]) == pytest.approx(V_SRC - R * I0, abs=1e-13)
    with pytest.raises(AcausalModelError, match="no parameter 'r2_R'"):
        rc.solve_initial_state({"r2_R": 1.0})
    with pytest.raises(AcausalModelError, match="'other.r1_R' is not a parameter of this block"):
        rc.solve_initial_state({"other.r1_R": 1.0})


def test_conflicting_weak_initial_values_meet_halfway_as_on_the_host():
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=1.0), elec.Resistor(ev, name="r1", R=1.0)
    c1 = elec.Capacitor(ev, name="c1", C=1.0, initial_voltage=0.2)
    c2 = elec.Capacitor(ev, name="c2", C=1.0, initial_voltage=0.6)  # in parallel with c1: one state
    g = elec.Ground(ev, name="g")
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c1, "p")
    ad.connect(c2, "p", r, "n")
    ad.connect(c1, "n", g, "p")
    ad.connect(c2, "n", g, "p")
    ad.connect(vs, "n", g, "p")
    with pytest.warns(Warning, match="was changed"):
        block = AcausalCompiler(ev, ad)(name="pc")
    assert block._model.initial_solver.depends_on_parameters
    for R in (1.0, 2.0):
        z = np.asarray(block.solve_initial_state({"r1_R": R}))
        np.testing.assert_allclose(z, [0.4], atol=1e-15)  # the least-squares compromise of 0.2 and 0.6
        np.testing.assert_allclose(z, block.consistent_initial_state({"r1_R": R}), atol=1e-15)


def test_state_independent_of_parameters_is_constant():
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=1.0), elec.Resistor(ev, name="r1", R=1.0)
    c = elec.Capacitor(ev, name="c1", C=1.0, initial_voltage=0.25, initial_voltage_fixed=True)
    g = elec.Ground(ev, name="g")
    ad.connect(vs, "p", r, "p")
    ad.connect(r, "n", c, "p")
    ad.connect(c, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    block = AcausalCompiler(ev, ad)(name="rc")
    assert not block._model.initial_solver.depends_on_parameters
    assert np.asarray(block.solve_initial_state({"r1_R": 3.0})).tolist() == [0.25]
    assert np.asarray(block.initial_states_for({"rc.r1_R": np.array([1.0, 2.0])})).tolist() == [[0.25], [0.25]]


def _simulate_diode(block, ctx):
    opts = jx.SimulatorOptions(rtol=1e-8, atol=1e-10, ode_solver_method="bdf")
    res = jx.simulate(block, ctx, (0.0, 2e-3), options=opts, recorded_signals={"i": block.get_output_port("cs_i")})
    return np.asarray(res.time), np.asarray(res.outputs["i"]), np.asarray(res.context.continuous_state)


def test_new_resistance_equals_a_fresh_compile_without_recompiling():
    dio = _diode_circuit()
    ctx = dio.create_context()
    _simulate_diode(dio, ctx)
    compiled = compile_count(dio)
    for R in (20.0,):
        new = dio.with_consistent_initial_state(ctx.with_parameter("rs_R", R))
        stale = np.asarray(ctx.continuous_state)
        assert np.max(np.abs(np.asarray(new.continuous_state) - stale)) > 1e-2  # the default state is not consistent
        t, i, z = _simulate_diode(dio, new)
        fresh = _diode_circuit(R)
        t_ref, i_ref, z_ref = _simulate_diode(fresh, fresh.create_context())
        # (A last-bit difference of the initial state may change BDF's step sequence, so the
        # recorded grids can differ: compare the start, which the initial state alone sets, and the end.)
        assert t[0] == t_ref[0] and t[-1] == t_ref[-1]
        assert i[0] == pytest.approx(i_ref[0], rel=1e-12)
        assert i[-1] == pytest.approx(i_ref[-1], abs=1e-10)
        np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-10)
    for R in (5.0, 40.0):  # more values: warm runs, from states the host solve agrees with
        new = dio.with_consistent_initial_state(ctx.with_parameter("rs_R", R))
        np.testing.assert_allclose(np.asarray(new.continuous_state), dio.consistent_initial_state({"rs_R": R}),
                                   rtol=1e-12, atol=1e-14)
        _simulate_diode(dio, new)
    assert compile_count(dio) == compiled  # one simulate program for every R
    assert dio._model.initial_solver.compiled_count() == 1  # and one initial-state solver


def _final_voltage(block, ctx, t_end=1.0, autodiff=False):
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12, enable_autodiff=autodiff)
    return jx.simulate(block, ctx, (0.0, t_end), options=opts).context.continuous_state[0]


def test_linear_circuit_new_resistance_against_closed_form_and_fresh_compile():
    rc = _rc_fixed_current()
    ctx = rc.create_context()
    assert float(_final_voltage(rc, ctx)) == pytest.approx(_closed_form(1.0, 1.0), abs=1e-9)
    compiled = compile_count(rc)
    for R in (2.0, 0.5):
        got = float(_final_voltage(rc, rc.with_consistent_initial_state(ctx.with_parameter("r1_R", R))))
        fresh = _rc_fixed_current(R)
        assert got == pytest.approx(float(_final_voltage(fresh, fresh.create_context())), abs=1e-10)
        assert got == pytest.approx(_closed_form(R, 1.0), abs=1e-9)
        # without the manual call simulate re-solves V(0) = 1 - R i0 itself (declare_initial_state)
        assert float(_final_voltage(rc, ctx.with_parameter("r1_R", R))) == pytest.approx(got, abs=1e-10)
    assert compile_count(rc) == compiled


def test_forward_derivative_wrt_resistance_sees_the_initial_state():
    rc = _rc_fixed_current()

    def final(R):
        ctx = rc.create_context()
        return _final_voltage(rc, rc.with_consistent_initial_state(ctx.with_parameter("r1_R", R)))

    R, eps = 2.0, 1e-5
    _, tangent = jax.jvp(final, (R,), (1.0,))
    fd = (float(_final_voltage(*_fresh(R + eps))) - float(_final_voltage(*_fresh(R - eps)))) / (2 * eps)
    e = np.exp(-1.0 / (R * CAP))
    analytic = -I0 * e * (1 + 1.0 / (R * CAP))  # d/dR (1 - R i0 exp(-t/(R C))) at t = 1
    assert float(tangent) == pytest.approx(fd, rel=1e-6)
    assert float(tangent) == pytest.approx(analytic, rel=1e-6)


def _fresh(R):
    block = _rc_fixed_current(R)
    return block, block.create_context()


@pytest.mark.slow  # reverse mode through the solver: a long compile on the shared 2-core machine
def test_gradient_wrt_resistance_matches_fresh_compile_finite_differences():
    rc = _rc_fixed_current()

    def final(R):
        ctx = rc.create_context()
        ctx = rc.with_consistent_initial_state(ctx.with_parameter("r1_R", R))
        return _final_voltage(rc, ctx, autodiff=True)

    R, eps = 2.0, 1e-5
    grad = float(jax.grad(final)(R))
    fd = (float(_final_voltage(*_fresh(R + eps))) - float(_final_voltage(*_fresh(R - eps)))) / (2 * eps)
    analytic = -I0 * np.exp(-1.0 / (R * CAP)) * (1 + 1.0 / (R * CAP))
    assert grad == pytest.approx(fd, rel=1e-6)
    assert grad == pytest.approx(analytic, rel=1e-6)


def test_simulate_batch_sweeps_resistance_like_fresh_compiles():
    rc = _rc_fixed_current()
    builder = jx.DiagramBuilder()
    b = builder.add(rc)
    diagram = builder.build()
    R = np.array([0.5, 1.0, 2.0])
    batches = {"rc.r1_R": R}
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    res = jx.simulate_batch(diagram, (0.0, 1.0), param_batches=batches, options=opts,
                            initial_states={"rc": rc.initial_states_for(batches)},
                            recorded_signals={"v": b.get_output_port("vm_v")})
    v = np.asarray(res.outputs["v"])
    for k, r in enumerate(R):
        fresh = _rc_fixed_current(float(r))
        fb = jx.DiagramBuilder()
        f = fb.add(fresh)
        fd = fb.build()
        ref = jx.simulate(fd, fd.create_context(), (0.0, 1.0), options=opts, recorded_signals={"v": f.get_output_port("vm_v")})
        v_ref = np.asarray(ref.outputs["v"])
        assert v[k, 0] == pytest.approx(v_ref[0], abs=1e-12)  # V(0) = 1 - R i0
        assert v[k, -1] == pytest.approx(v_ref[-1], abs=1e-10)
        assert v[k, -1] == pytest.approx(_closed_form(float(r), 1.0), abs=1e-9)


def test_scaled_block_solves_the_scaled_state():
    rc = _rc_fixed_current(scale=True)
    z = np.asarray(rc.solve_initial_state({"r1_R": 3.0}))
    np.testing.assert_allclose(z * rc.state_scale, [V_SRC - 3.0 * I0], atol=1e-13)
    np.testing.assert_allclose(z, rc.consistent_initial_state({"r1_R": 3.0}), atol=1e-13)


def test_algebraic_rows_solved_for_a_state_set_by_hand():
    """keep_differential=True: the capacitor voltage set by hand stays, the diode loop is solved
    for it (against brentq on Rs i(vd) + vd = vs - vc); the run then starts without trouble."""
    from scipy.optimize import brentq

    dio = _diode_circuit()
    k_v, k_i = dio.state_index("c_V"), dio.state_index("cs_I")
    for R, vc in ((10.0, 0.8), (25.0, 1.2)):
        ctx = dio.create_context().with_parameter("rs_R", R)
        z = np.array(ctx.continuous_state)
        z[k_v] = vc
        new = dio.with_consistent_initial_state(ctx.with_continuous_state(z), keep_differential=True)
        got = np.asarray(new.continuous_state)

        def i_d(vd):
            return 1e-6 * np.expm1(vd / 0.04) + vd / 1e8

        vd = brentq(lambda v: R * i_d(v) + v - (2.0 - vc), -1.0, 2.0, xtol=1e-15, rtol=1e-15)
        assert got[k_v] == vc
        assert got[k_i] == pytest.approx(i_d(vd), rel=1e-10)
    t, i, _z = _simulate_diode(dio, new)
    assert i[0] == pytest.approx(got[k_i], rel=1e-12) and t[-1] == pytest.approx(2e-3)
