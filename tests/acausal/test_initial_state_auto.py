"""The consistent initial state follows a parameter given only through the context
(`ctx.with_parameter`, no `with_consistent_initial_state` call): `AcausalSystem` declares its
JAX initial-state solver (`LeafSystem.declare_initial_state`) and `simulate` applies it at t0.
Each run against the manual call and against a fresh compile at the new value."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.simulation.simulator import compile_count, simulate_segment

from .test_initial_state import _closed_form, _diode_circuit, _final_voltage, _fresh, _rc_fixed_current, _simulate_diode


def test_diode_circuit_new_resistance_through_the_context_only():
    dio = _diode_circuit()
    ctx = dio.create_context()
    _simulate_diode(dio, ctx)
    compiled = compile_count(dio)
    for R in (20.0, 5.0):
        t, i, z = _simulate_diode(dio, ctx.with_parameter("rs_R", R))
        t_m, i_m, z_m = _simulate_diode(dio, dio.with_consistent_initial_state(ctx.with_parameter("rs_R", R)))
        fresh = _diode_circuit(R)
        _t_ref, i_ref, z_ref = _simulate_diode(fresh, fresh.create_context())
        assert i[0] == pytest.approx(i_m[0], rel=1e-12) and i[0] == pytest.approx(i_ref[0], rel=1e-12)
        np.testing.assert_allclose(z, z_m, rtol=0, atol=1e-10)
        np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-10)
    assert compile_count(dio) == compiled  # the default, the context-only and the manual runs share one program


def test_rc_new_resistance_through_the_context_only_and_segments():
    rc = _rc_fixed_current()
    ctx = rc.create_context()
    for R in (2.0, 0.5):
        got = float(_final_voltage(rc, ctx.with_parameter("r1_R", R)))
        assert got == pytest.approx(float(_final_voltage(*_fresh(R))), abs=1e-10)
        assert got == pytest.approx(_closed_form(R, 1.0), abs=1e-9)
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    first = simulate_segment(rc, ctx.with_parameter("r1_R", 2.0), (0.0, 0.4), 0.0, options=opts)
    second = simulate_segment(rc, first.context, (0.4, 1.0), 0.0, options=opts)
    assert float(second.context.continuous_state[0]) == pytest.approx(_closed_form(2.0, 1.0), abs=1e-9)


def test_scaled_block_through_the_context_only():
    rc = _rc_fixed_current(scale=True)
    ctx = rc.create_context().with_parameter("r1_R", 3.0)
    res = jx.simulate(rc, ctx, (0.0, 1.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    v = float(res.context.continuous_state[0] * rc.state_scale[0])
    assert v == pytest.approx(_closed_form(3.0, 1.0), abs=1e-9)


def test_state_set_by_hand_keeps_its_differential_rows():
    """Only the algebraic rows are solved for a hand-set state, as keep_differential=True does."""
    dio = _diode_circuit()
    k_v = dio.state_index("c_V")
    ctx = dio.create_context().with_parameter("rs_R", 25.0)
    z = np.array(ctx.continuous_state)
    z[k_v] = 1.2
    by_hand = ctx.with_continuous_state(z)
    t, i, zf = _simulate_diode(dio, by_hand)
    t_m, i_m, zf_m = _simulate_diode(dio, dio.with_consistent_initial_state(by_hand, keep_differential=True))
    assert i[0] == pytest.approx(i_m[0], rel=1e-12)
    np.testing.assert_allclose(zf, zf_m, rtol=0, atol=1e-10)


def test_forward_derivative_through_the_context_only():
    rc = _rc_fixed_current()

    def final(R):
        return _final_voltage(rc, rc.create_context().with_parameter("r1_R", R))

    R, eps = 2.0, 1e-5
    _, tangent = jax.jvp(final, (R,), (1.0,))
    fd = (float(_final_voltage(*_fresh(R + eps))) - float(_final_voltage(*_fresh(R - eps)))) / (2 * eps)
    assert float(tangent) == pytest.approx(fd, rel=1e-6)


@pytest.mark.slow  # reverse mode through the solver: a long compile on the shared 2-core machine
def test_gradient_through_the_context_only_matches_fresh_compile_finite_differences():
    rc = _rc_fixed_current()

    def final(R):
        return _final_voltage(rc, rc.create_context().with_parameter("r1_R", R), autodiff=True)

    R, eps = 2.0, 1e-5
    grad = float(jax.grad(final)(R))
    fd = (float(_final_voltage(*_fresh(R + eps))) - float(_final_voltage(*_fresh(R - eps)))) / (2 * eps)
    assert grad == pytest.approx(fd, rel=1e-6)
    assert grad == pytest.approx(-0.2 * np.exp(-1.0 / (R * 0.5)) * (1 + 1.0 / (R * 0.5)), rel=1e-6)


def test_simulate_batch_without_initial_states_equals_fresh_compiles():
    rc = _rc_fixed_current()
    builder = jx.DiagramBuilder()
    b = builder.add(rc)
    diagram = builder.build()
    R = np.array([0.5, 1.0, 2.0])
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    res = jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"rc.r1_R": R}, options=opts,
                            recorded_signals={"v": b.get_output_port("vm_v")})
    manual = jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"rc.r1_R": R}, options=opts,
                               initial_states={"rc": rc.initial_states_for({"rc.r1_R": R})},
                               recorded_signals={"v": b.get_output_port("vm_v")})
    v, v_manual = np.asarray(res.outputs["v"]), np.asarray(manual.outputs["v"])
    for k, r in enumerate(R):
        fresh = _rc_fixed_current(float(r))
        fb = jx.DiagramBuilder()
        f = fb.add(fresh)
        fdiag = fb.build()
        ref = jx.simulate(fdiag, fdiag.create_context(), (0.0, 1.0), options=opts,
                          recorded_signals={"v": f.get_output_port("vm_v")})
        v_ref = np.asarray(ref.outputs["v"])
        assert v[k, 0] == pytest.approx(v_ref[0], abs=1e-12)
        assert v[k, -1] == pytest.approx(v_ref[-1], abs=1e-10)
        assert v[k, -1] == pytest.approx(v_manual[k, -1], abs=1e-10)
