"""`AcausalCompiler(scale=True)`: a badly scaled circuit (R = 1 MOhm, C = 1 nF, L = 1 mH:
volts and micro-amps in one state) against its closed form and against the unscaled model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, EqnEnv, NeuralDAEBlock
from jaxonomy.acausal import electrical as elec

from .helpers import run

R, L, C, V = 1e6, 1e-3, 1e-9, 1.0
T_END = 5e-3
I_PEAK = V / R  # the current's scale (its peak is within 0.1% of V / R)


def _rlc(scale, sensors=True):
    ev, ad = EqnEnv(), AcausalDiagram(name="rlc")
    vs = elec.VoltageSource(ev, name="vs", v=V)
    r = elec.Resistor(ev, name="r", R=R)
    ind = elec.Inductor(ev, name="l", L=L, initial_current=0.0, initial_current_fixed=True)
    c = elec.Capacitor(ev, name="c", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    g = elec.Ground(ev, name="g")
    ad.connect(vs, "n", g, "p")
    ad.connect(vs, "p", r, "p")
    ad.connect(c, "n", g, "p")
    ad.connect(ind, "n", c, "p")
    if sensors:
        cs, vm = elec.CurrentSensor(ev, name="cs"), elec.VoltageSensor(ev, name="vm")
        ad.connect(r, "n", cs, "p")
        ad.connect(cs, "n", ind, "p")
        ad.connect(vm, "p", c, "p")
        ad.connect(vm, "n", g, "p")
    else:
        ad.connect(r, "n", ind, "p")
    compiler = AcausalCompiler(ev, ad, scale=scale)
    return compiler, compiler(name="rlc")


def _closed_form(t):
    s1, s2 = np.roots([L * C, R * C, 1.0])  # both real: strongly overdamped
    current = V * (np.exp(s1 * t) - np.exp(s2 * t)) / (L * (s1 - s2))
    v_c = V * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    return current, v_c


def test_scale_factors_are_nominal_magnitudes_in_powers_of_two():
    compiler, block = _rlc(scale=True)
    layout = [name for name, _ in block.continuous_state_layout()]
    d = dict(zip(layout, block.state_scale))
    assert 0.5 * I_PEAK <= d["l_I"] <= 2 * I_PEAK  # the current's nominal is V / R (its initial excursion)
    assert d["c_V"] == 1.0  # the capacitor voltage's is its equilibrium, V
    assert np.all(np.log2(block.state_scale) == np.round(np.log2(block.state_scale)))  # exact to undo
    assert compiler.scaling["residual_scale"][layout.index("l_I")] == 1.0 / d["l_I"]
    assert "scaling" in compiler.stage_times
    unscaled_compiler, unscaled = _rlc(scale=False)
    assert unscaled.state_scale is None and unscaled_compiler.scaling is None


def test_scaled_rlc_matches_closed_form_and_unscaled_model():
    t, y = run(_rlc(scale=True)[1], T_END, ["cs_i", "vm_v"], rtol=1e-10, atol=1e-12, method="bdf")
    i_ref, v_ref = _closed_form(t)
    assert np.max(np.abs(y["cs_i"] - i_ref)) < 1e-8 * I_PEAK
    assert np.max(np.abs(y["vm_v"] - v_ref)) < 1e-8 * V
    # The unscaled model needs an absolute tolerance far below the micro-amp current to agree.
    t_u, y_u = run(_rlc(scale=False)[1], T_END, ["cs_i", "vm_v"], rtol=1e-10, atol=1e-16, method="bdf")
    i_u_ref, v_u_ref = _closed_form(t_u)
    assert np.max(np.abs(y_u["cs_i"] - i_u_ref)) < 1e-7 * I_PEAK
    assert np.max(np.abs(y_u["vm_v"] - v_u_ref)) < 1e-8 * V
    assert t[-1] == t_u[-1] == T_END  # the two runs share their last sample
    assert abs(y["cs_i"][-1] - y_u["cs_i"][-1]) < 1e-8 * I_PEAK
    assert abs(y["vm_v"][-1] - y_u["vm_v"][-1]) < 1e-9 * V


def test_scaled_model_resolves_the_microamp_current_at_a_loose_tolerance():
    # atol = 1e-6 is the size of the current itself: unscaled, the error test ignores it (4.5% error).
    t, y = run(_rlc(scale=True)[1], T_END, ["cs_i"], rtol=1e-6, atol=1e-6, method="bdf")
    assert np.max(np.abs(y["cs_i"] - _closed_form(t)[0])) < 1e-4 * I_PEAK


def test_state_output_and_initial_state_of_a_scaled_block():
    _compiler, block = _rlc(scale=True, sensors=False)
    d = block.state_scale
    ctx = block.create_context()
    z = np.array([0.3, 0.7]) / d  # the context holds the scaled state
    ctx = ctx.with_continuous_state(z)
    np.testing.assert_allclose(np.asarray(block.get_output_port("x").eval(ctx)), [0.3, 0.7], rtol=0, atol=0)
    np.testing.assert_allclose(block.consistent_initial_state({"l_L": 2e-3}), [0.0, 0.0])


def test_neural_correction_of_a_scaled_block_is_physical():
    """C dVc/dt = I + C beta Vc added as a correction on the scaled RLC: against the matrix exponential
    of the corrected linear system (physical units, the solver's scaled state)."""
    _compiler, block = _rlc(scale=True)
    i_row, v_row = block.state_index("l_I"), block.state_index("c_V")
    beta = -300.0
    w = np.zeros((1, 2))
    w[0, v_row] = beta
    hybrid = NeuralDAEBlock(block, lambda x, th: th["w"] @ x, {"w": w}, rows=["c_V"])
    assert np.array_equal(hybrid.state_scale, block.state_scale)
    t, y = run(hybrid, T_END, ["cs_i", "vm_v"], rtol=1e-10, atol=1e-12, method="bdf")
    a = np.zeros((3, 3))  # [I, Vc, 1]
    a[0, :] = [-R / L, -1.0 / L, V / L]
    a[1, :2] = [1.0 / C, beta]
    ref = np.array([expm(a * tk)[:2, 2] for tk in t])  # from [0, 0, 1]
    assert np.max(np.abs(y["cs_i"] - ref[:, 0])) < 1e-8 * I_PEAK
    assert np.max(np.abs(y["vm_v"] - ref[:, 1])) < 1e-8 * V
    assert abs(y["vm_v"][-1] - _closed_form(t[-1:])[1][0]) > 0.05  # the correction changed the response
    assert i_row != v_row


def test_algebraic_rows_are_equilibrated_and_stay_consistent():
    from .test_nonlinear_and_causal import _rectifier  # the diode loop stays implicit (algebraic rows)

    compiler = _rectifier()
    compiler.scale = True
    block = compiler(name="rect")
    info = compiler.scaling
    model = block._model
    n_ode = model.n_ode
    assert len(block.z0) > n_ode  # there are algebraic rows to scale
    assert info["condition_after"] < info["condition_before"]
    params = {name: np.asarray(v) for name, v in model.params}
    inputs = tuple(u.default for u in model.inputs)
    # The scaled model at the scaled initial state: the algebraic residuals vanish, and every
    # row is the physical one times its factor.
    rhs_s = np.asarray(model.np_fn(0.0, block.z0, params, inputs)[0])
    rhs_p = np.asarray(model.base.np_fn(0.0, block.z0 * block.state_scale, params, inputs)[0])
    np.testing.assert_allclose(rhs_s, rhs_p * info["residual_scale"], rtol=0, atol=0)
    assert np.max(np.abs(rhs_s[n_ode:])) < 1e-10
    with pytest.warns(UserWarning, match=r"after scaling, the Jacobian .* \(above condition_number_threshold=1\)"):
        strict = _rectifier()
        strict.scale, strict.condition_number_threshold = True, 1.0
        strict(name="rect_strict")
