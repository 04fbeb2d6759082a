"""Discrete PIDs against their transfer functions, anti-windup in closed loop, and tuning rules."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import (
    Constant,
    LTISystem,
    PIDController2DOF,
    PIDDiscrete,
    simc,
    tyreus_luyben,
    ultimate_gain,
    ziegler_nichols_step,
    ziegler_nichols_ultimate,
)
from jaxonomy.library.base import SourceBlock

DT = 0.05
N_FILT = 20.0


def _error_signal(t):
    return np.sin(t) + 0.3 * np.cos(3.0 * t)


def _samples(results, name, times):
    t = np.asarray(results.time)
    idx = [np.flatnonzero(t <= tk + 1e-12)[-1] for tk in times]
    return np.asarray(results.outputs[name])[idx]


def _derivative_tf(filter_type, dt, N):
    """D(z) as (num, den) in descending powers of z, written from its definition."""
    if filter_type == "none":  # (z - 1)/(dt z)
        return np.array([1.0, -1.0]), np.array([dt, 0.0])
    if filter_type == "forward":  # N / (1 + N dt/(z - 1))
        return N * np.array([1.0, -1.0]), np.array([1.0, N * dt - 1.0])
    if filter_type == "backward":  # N / (1 + N dt z/(z - 1))
        return N * np.array([1.0, -1.0]), np.array([1.0 + N * dt, -1.0])
    # bilinear: N / (1 + N dt/2 (z + 1)/(z - 1))
    return N * np.array([1.0, -1.0]), np.array([1.0 + N * dt / 2, N * dt / 2 - 1.0])


def _pid_tf(kp, ki, kd, filter_type, dt, N):
    """kp + ki dt/(z - 1) + kd D(z) as one rational function of z."""
    dn, dd = _derivative_tf(filter_type, dt, N)
    i_num, i_den = np.array([ki * dt]), np.array([1.0, -1.0])
    den = np.polymul(i_den, dd)
    num = np.polyadd(np.polyadd(kp * den, np.polymul(i_num, dd)), np.polymul(kd * dn, i_den))
    return num, den


@pytest.mark.parametrize("filter_type", ["none", "forward", "backward", "bilinear"])
def test_pid_discrete_matches_its_transfer_function(filter_type):
    kp, ki, kd = 1.5, 0.8, 0.2
    b = jx.DiagramBuilder()
    e = b.add(SourceBlock(lambda t: jnp.sin(t) + 0.3 * jnp.cos(3.0 * t), name="e"))
    pid = b.add(PIDDiscrete(DT, kp=kp, ki=ki, kd=kd, filter_type=filter_type, filter_coefficient=N_FILT, name="pid"))
    b.connect(e.output_ports[0], pid.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), recorded_signals={"u": pid.output_ports[0]})
    tk = np.arange(40) * DT
    num, den = _pid_tf(kp, ki, kd, filter_type, DT, N_FILT)
    _, u_ref = scipy.signal.dlsim((num, den, DT), _error_signal(tk), t=tk)
    np.testing.assert_allclose(_samples(res, "u", tk), u_ref[:, 0], atol=1e-10)
    assert pid.get_feedthrough() == []  # sampled and held: no algebraic loops


def test_pid_discrete_initial_state_internal_and_external():
    ki = 0.5
    b = jx.DiagramBuilder()
    e = b.add(Constant(1.0, name="e"))
    ic = b.add(Constant(3.0, name="ic"))
    p_int = b.add(PIDDiscrete(DT, kp=0.0, ki=ki, kd=0.0, initial_state=2.0, name="p_int"))
    p_ext = b.add(PIDDiscrete(DT, kp=0.0, ki=ki, kd=0.0, initial_state=2.0, enable_external_initial_state=True,
                              name="p_ext"))
    b.connect(e.output_ports[0], p_int.input_ports[0])
    b.connect(e.output_ports[0], p_ext.input_ports[0])
    b.connect(ic.output_ports[0], p_ext.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 0.5),
                      recorded_signals={"a": p_int.output_ports[0], "b": p_ext.output_ports[0]})
    tk = np.arange(10) * DT
    np.testing.assert_allclose(_samples(res, "a", tk), ki * (2.0 + tk), atol=1e-12)
    np.testing.assert_allclose(_samples(res, "b", tk), ki * (3.0 + tk), atol=1e-12)


def test_2dof_weights_match_the_transfer_functions():
    kp, ki, kd, bw, cw = 2.0, 1.0, 0.1, 0.6, 0.3
    builder = jx.DiagramBuilder()
    r = builder.add(SourceBlock(lambda t: jnp.sin(t), name="r"))
    y = builder.add(SourceBlock(lambda t: 0.5 * jnp.sin(2.0 * t), name="y"))
    pid = builder.add(PIDController2DOF(DT, kp=kp, ki=ki, kd=kd, b=bw, c=cw, filter_type="backward",
                                        filter_coefficient=N_FILT, name="pid"))
    builder.connect(r.output_ports[0], pid.input_ports[0])
    builder.connect(y.output_ports[0], pid.input_ports[1])
    d = builder.build()
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), recorded_signals={"u": pid.output_ports[0]})
    tk = np.arange(40) * DT
    rk, yk = np.sin(tk), 0.5 * np.sin(2.0 * tk)
    # u = kp (b r - y) + ki dt/(z-1) (r - y) + kd D(z) (c r - y); the signals start at 0, so a
    # zero initial condition is the same as the block's "no kick on the first sample".
    dn, dd = _derivative_tf("backward", DT, N_FILT)
    i_part = scipy.signal.dlsim(([ki * DT], [1.0, -1.0], DT), rk - yk, t=tk)[1][:, 0]
    d_part = scipy.signal.dlsim((kd * dn, dd, DT), cw * rk - yk, t=tk)[1][:, 0]
    np.testing.assert_allclose(_samples(res, "u", tk), kp * (bw * rk - yk) + i_part + d_part, atol=1e-10)


def test_2dof_derivative_on_measurement_has_no_setpoint_kick():
    def run(on_measurement):
        builder = jx.DiagramBuilder()
        r = builder.add(SourceBlock(lambda t: jnp.where(t >= 0.5 - 1e-9, 1.0, 0.0), name="r"))
        y = builder.add(Constant(0.0, name="y"))
        pid = builder.add(PIDController2DOF(DT, kp=1.0, ki=0.0, kd=2.0, filter_type="none",
                                            derivative_on_measurement_only=on_measurement, name="pid"))
        builder.connect(r.output_ports[0], pid.input_ports[0])
        builder.connect(y.output_ports[0], pid.input_ports[1])
        d = builder.build()
        res = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"u": pid.output_ports[0]})
        return _samples(res, "u", [0.45, 0.5, 0.55])

    np.testing.assert_allclose(run(True), [0.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(run(False), [0.0, 1.0 + 2.0 / DT, 1.0], atol=1e-9)  # the kick kd * 1/dt


def _saturated_loop(method):
    """PI on 1/(s + 1) with |u| <= 1.2 and a unit setpoint: the integral winds up during the rise."""
    builder = jx.DiagramBuilder()
    r = builder.add(Constant(1.0, name="r"))
    plant = builder.add(LTISystem(-1.0, 1.0, 1.0, 0.0, name="plant"))
    pid = builder.add(PIDController2DOF(0.01, kp=1.0, ki=4.0, kd=0.0, output_min=-1.2, output_max=1.2,
                                        anti_windup_method=method, name="pid"))
    builder.connect(r.output_ports[0], pid.input_ports[0])
    builder.connect(plant.output_ports[0], pid.input_ports[1])
    builder.connect(pid.output_ports[0], plant.input_ports[0])
    d = builder.build()
    res = jx.simulate(d, d.create_context(), (0.0, 15.0),
                      recorded_signals={"y": plant.output_ports[0], "u": pid.output_ports[0]})
    t, y, u = res.time, res.outputs["y"], res.outputs["u"]
    outside = np.flatnonzero(np.abs(y - 1.0) > 0.02)
    settling = t[outside[-1]] if outside.size else 0.0
    saturated = np.isclose(np.abs(u), 1.2)
    leave = t[np.flatnonzero(saturated)[-1]] if saturated.any() else 0.0
    return settling, float(np.max(y) - 1.0), leave, float(np.max(np.abs(u)))


def test_anti_windup_recovers_from_saturation_faster():
    t_none, over_none, _, umax = _saturated_loop("none")
    t_clamp, over_clamp, _, _ = _saturated_loop("clamping")
    t_back, over_back, _, _ = _saturated_loop("back_calculation")
    assert umax == pytest.approx(1.2)  # the loop does saturate
    assert over_none > 0.1  # windup: a large overshoot
    # Measured: 2 % settling 6.6 s and 18 % overshoot without anti-windup; 3.1-3.2 s and 5 % with it.
    assert t_clamp < 0.6 * t_none and t_back < 0.6 * t_none
    assert over_clamp < 0.5 * over_none and over_back < 0.5 * over_none


def test_pid_parameter_errors():
    with pytest.raises(ParameterError, match="filter_type='lowpass' is not one of"):
        PIDDiscrete(0.1, filter_type="lowpass", name="p")
    with pytest.raises(ParameterError, match="output_min=1.0 is above output_max=-1.0"):
        PIDController2DOF(0.1, output_min=1.0, output_max=-1.0, name="p")
    with pytest.raises(ParameterError, match="anti_windup_method"):
        PIDController2DOF(0.1, anti_windup_method="magic", name="p")
    with pytest.raises(ParameterError, match="dt=0.0 must be a positive"):
        PIDDiscrete(0.0, name="p")


def test_ziegler_nichols_from_the_ultimate_gain_of_a_third_order_plant():
    plant = LTISystem(*_cubed_lag())
    Ku, Tu = ultimate_gain(plant)  # 1/(s+1)^3: phase -180 deg at w = sqrt(3), |G| = 1/8
    assert Ku == pytest.approx(8.0, rel=1e-10)
    assert Tu == pytest.approx(2 * math.pi / math.sqrt(3.0), rel=1e-10)
    g = ziegler_nichols_ultimate(Ku, Tu, "PID")
    assert (g.kp, g.Ti, g.Td) == pytest.approx((4.8, Tu / 2, Tu / 8))
    assert g.ki == pytest.approx(g.kp / g.Ti) and g.kd == pytest.approx(g.kp * g.Td)
    assert ziegler_nichols_ultimate(Ku, Tu, "PI").Ti == pytest.approx(Tu / 1.2)
    assert ziegler_nichols_ultimate(Ku, Tu, "P").ki == 0.0
    tl = tyreus_luyben(Ku, Tu, "PID")
    assert (tl.kp, tl.Ti, tl.Td) == pytest.approx((8.0 / 2.2, 2.2 * Tu, Tu / 6.3))
    with pytest.raises(ParameterError, match="never crosses -180"):
        ultimate_gain(LTISystem(-1.0, 1.0, 1.0, 0.0))


def _cubed_lag():
    A = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -1.0]])
    return A, np.array([[0.0], [0.0], [1.0]]), np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1))


def test_ziegler_nichols_step_and_simc_rules():
    g = ziegler_nichols_step(gain=2.0, dead_time=0.5, time_constant=4.0, controller="PID")
    assert (g.kp, g.Ti, g.Td) == pytest.approx((1.2 * 4.0 / (2.0 * 0.5), 1.0, 0.25))
    assert ziegler_nichols_step(2.0, 0.5, 4.0, "PI").Ti == pytest.approx(0.5 / 0.3)
    # Skogestad (2003): FOPDT k=2, tau1=10, theta=1, tau_c=theta: Kc = 10/(2*2), tau_I = min(10, 8).
    pi = simc(2.0, 10.0, 1.0)
    assert (pi.kp, pi.Ti, pi.kd) == pytest.approx((2.5, 8.0, 0.0))
    # SOPDT tau2 = 3: series Kc=2.5, tau_I=8, tau_D=3 -> parallel kp = 2.5*(1+3/8), Ti = 11, Td = 3/(1+3/8).
    pid = simc(2.0, 10.0, 1.0, time_constant_2=3.0)
    assert (pid.kp, pid.Ti, pid.Td) == pytest.approx((2.5 * 1.375, 11.0, 3.0 / 1.375))
    assert pid.kd == pytest.approx(2.5 * 3.0)  # kd is form-invariant: Kc * tau_D
    integ = simc(0.5, 0.0, 2.0, integrating=True)
    assert (integ.kp, integ.Ti) == pytest.approx((0.5, 16.0))
    assert "Skogestad" in pi.method and "Ziegler" in g.method
    with pytest.raises(ParameterError, match="pass tau_c"):
        simc(1.0, 1.0, 0.0)
    assert simc(1.0, 1.0, 0.0, tau_c=0.5).kp == pytest.approx(2.0)


def test_metadata_of_the_pid_blocks():
    from jaxonomy.framework.metadata import get_block_info

    for cls in (PIDDiscrete, PIDController2DOF):
        info = get_block_info(cls)
        assert info.category == "control" and info.summary and len(info.parameters) >= 9
        assert info.parameter("filter_type").choices == ("none", "forward", "backward", "bilinear")
        cls(**info.example_args)
    assert get_block_info(PIDController2DOF).parameter("anti_windup_method").choices == (
        "none", "clamping", "back_calculation")
