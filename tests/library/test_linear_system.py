"""LTI blocks against SciPy and python-control references."""

from __future__ import annotations

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import jaxonomy as jx
from jaxonomy.framework.errors import AlgebraicLoopError, ParameterError
from jaxonomy.library import (
    PID,
    Constant,
    Derivative,
    LTISystem,
    LTISystemDiscrete,
    PIDContinuous,
    TransferFunction,
    TransferFunctionDiscrete,
)
from jaxonomy.library.base import ReduceBlock, SourceBlock

TIGHT = jx.SimulatorOptions(rtol=1e-11, atol=1e-12)


def _samples(results, name, times):
    """The last recorded value at or before each time (the value held after a tick at that time)."""
    t = np.asarray(results.time)
    idx = [np.flatnonzero(t <= tk + 1e-12)[-1] for tk in times]
    return np.asarray(results.outputs[name])[idx]


def _forced_response(A, B, C, D, u_const, t):
    """Exact response to a constant input from zero state (block expm)."""
    n, m = B.shape
    out = []
    for tk in t:
        E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * tk)
        x = E[:n, n:] @ u_const
        out.append(C @ x + D @ u_const)
    return np.array(out)


def test_mimo_state_space_matches_exact_solution():
    A = np.array([[0.0, 1.0, 0.0], [-2.0, -0.4, 1.0], [0.0, 0.0, -3.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    D = np.array([[0.0, 0.5], [0.0, 0.0]])
    u = np.array([1.0, -0.5])
    b = jx.DiagramBuilder()
    src = b.add(Constant(jnp.asarray(u), name="u"))
    sys = b.add(LTISystem(A, B, C, D, name="sys"))
    b.connect(src.output_ports[0], sys.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 3.0), options=TIGHT, recorded_signals={"y": sys.output_ports[0]})
    ref = _forced_response(A, B, C, D, u, res.time)
    np.testing.assert_allclose(res.outputs["y"], ref, atol=1e-8)
    assert sys.get_feedthrough() == [(0, 0)]  # D != 0: direct feedthrough


def test_scalar_first_order_lag_and_initial_state():
    lag = LTISystem(-2.0, 2.0, 1.0, 0.0, initialize_states=1.0, name="lag")
    assert lag.get_feedthrough() == []
    lag.input_ports[0].fix_value(0.5)
    res = jx.simulate(lag, lag.create_context(), (0.0, 2.0), options=TIGHT, recorded_signals={"y": lag.output_ports[0]})
    assert res.outputs["y"].shape == (len(res.time),)  # scalar output
    np.testing.assert_allclose(res.outputs["y"], 0.5 + 0.5 * np.exp(-2.0 * res.time), atol=1e-9)


def test_feedthrough_loop_is_reported():
    b = jx.DiagramBuilder()
    s1 = b.add(LTISystem(-1.0, 1.0, 1.0, 1.0, name="s1"))
    s2 = b.add(LTISystem(-1.0, 1.0, 1.0, 2.0, name="s2"))
    b.connect(s1.output_ports[0], s2.input_ports[0])
    b.connect(s2.output_ports[0], s1.input_ports[0])
    with pytest.raises(AlgebraicLoopError, match="s1"):
        b.build().create_context()


def test_shape_errors_name_the_block_and_matrix():
    with pytest.raises(ParameterError, match=r"LTISystem 'bad': B has shape \(3, 1\), but A is 2x2"):
        LTISystem(np.eye(2), np.ones((3, 1)), np.ones((1, 2)), 0.0, name="bad")
    with pytest.raises(ParameterError, match=r"D has shape \(2, 2\).*must be \(1, 1\)"):
        LTISystem(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((2, 2)), name="bad")
    with pytest.raises(ParameterError, match="initialize_states has 3"):
        LTISystem(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0.0, initialize_states=[1, 2, 3], name="bad")
    with pytest.raises(ParameterError, match="improper"):
        TransferFunction([1.0, 0.0, 0.0], [1.0, 1.0], name="tf")


@pytest.mark.parametrize("num,den", [([1.0], [1.0, 2.0, 1.0]), ([2.0, 1.0], [1.0, 0.6, 4.0]),
                                     ([1.0, 3.0, 2.0], [1.0, 4.0, 6.0, 4.0]), ([0.5, 1.0], [2.0, 1.0])])
def test_transfer_function_realisation_and_step_response(num, den):
    tf = TransferFunction(num, den, name="tf")
    A, B, C, D = (np.asarray(M) for M in tf._matrices({}))
    n_ref, d_ref = scipy.signal.ss2tf(A, B, C, D)
    ctrl = control.ss2tf(control.tf2ss(num, den))
    # Same transfer function as python-control's realisation (normalised by the leading den coefficient).
    num_c, den_c = np.squeeze(ctrl.num[0][0]), np.squeeze(ctrl.den[0][0])
    w = np.array([0.1, 1.0, 7.0])
    g_ours = np.polyval(n_ref[0], 1j * w) / np.polyval(d_ref, 1j * w)
    g_ctrl = np.polyval(num_c, 1j * w) / np.polyval(den_c, 1j * w)
    np.testing.assert_allclose(g_ours, g_ctrl, rtol=1e-10)
    np.testing.assert_allclose(g_ours, np.polyval(num, 1j * w) / np.polyval(den, 1j * w), rtol=1e-10)

    tf.input_ports[0].fix_value(1.0)
    res = jx.simulate(tf, tf.create_context(), (0.0, 6.0), options=TIGHT, recorded_signals={"y": tf.output_ports[0]})
    picks = np.unique(np.linspace(1, len(res.time) - 1, 25).astype(int))
    # scipy.signal.step wants a uniform grid: evaluate it on [0, t] for each recorded time t.
    y_ref = [scipy.signal.step((num, den), T=[0.0, res.time[k]])[1][-1] for k in picks]
    np.testing.assert_allclose(res.outputs["y"][picks], y_ref, atol=1e-8)


def test_pid_realisation_matches_its_transfer_function_and_simulation():
    kp, ki, kd, n, i0 = 2.0, 1.5, 0.3, 40.0, 0.4
    pid = PID(kp=kp, ki=ki, kd=kd, n=n, initial_state=i0, name="pid")
    assert PIDContinuous is PID
    A, B, C, D = (np.asarray(M) for M in pid._matrices(pid.default_parameters()))
    s = control.tf("s")
    ref = kp + ki / s + kd * n * s / (s + n)
    ours = control.ss(A, B, C, D)
    w = np.logspace(-2, 3, 7)
    np.testing.assert_allclose(ours(1j * w), ref(1j * w), rtol=1e-10)

    pid.input_ports[0].fix_value(1.0)  # e = 1: u = kp + ki (i0 + t) + kd n exp(-n t)
    res = jx.simulate(pid, pid.create_context(), (0.0, 1.0), options=TIGHT, recorded_signals={"u": pid.output_ports[0]})
    t = res.time
    np.testing.assert_allclose(res.outputs["u"], kp + ki * (i0 + t) + kd * n * np.exp(-n * t), atol=1e-7)


def test_pid_external_initial_state():
    b = jx.DiagramBuilder()
    e = b.add(Constant(1.0, name="e"))
    ic = b.add(Constant(2.0, name="ic"))
    pid = b.add(PID(kp=1.0, ki=0.5, kd=0.0, n=10.0, enable_external_initial_state=True, name="pid"))
    b.connect(e.output_ports[0], pid.input_ports[0])
    b.connect(ic.output_ports[0], pid.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), options=TIGHT, recorded_signals={"u": pid.output_ports[0]})
    t, u = res.time[1:], res.outputs["u"][1:]  # after the capture at t0
    np.testing.assert_allclose(u, 1.0 + 0.5 * (2.0 + t), atol=1e-8)


def test_derivative_of_a_sine_matches_the_exact_filter_response():
    N, w = 50.0, 2.0
    b = jx.DiagramBuilder()
    src = b.add(SourceBlock(lambda t: jnp.sin(w * t), name="sine"))
    der = b.add(Derivative(filter_coefficient=N, name="der"))
    b.connect(src.output_ports[0], der.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 3.0), options=TIGHT, recorded_signals={"y": der.output_ports[0]})
    t = res.time
    # x' = -N x + sin(w t), x(0) = 0; y = N (u - N x).
    x = (N * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-N * t)) / (N**2 + w**2)
    np.testing.assert_allclose(res.outputs["y"], N * (np.sin(w * t) - N * x), atol=1e-7)
    late = t > 0.5
    # Close to the true derivative, up to the filter error |jw N/(jw + N) - jw| <= w^2/N.
    np.testing.assert_allclose(res.outputs["y"][late], w * np.cos(w * t[late]), atol=w**2 / N + 1e-3)


def _sampled_source(name):
    return SourceBlock(lambda t: jnp.array([jnp.sin(t), jnp.cos(3.0 * t)]), name=name)


def test_discrete_state_space_matches_dlsim():
    dt = 0.1
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])
    B = np.array([[1.0, 0.0], [0.5, 1.0]])
    C = np.array([[1.0, 0.0], [1.0, -1.0]])
    D = np.array([[0.0, 0.3], [0.1, 0.0]])
    x0 = np.array([0.5, -0.2])
    b = jx.DiagramBuilder()
    src = b.add(_sampled_source("u"))
    sys = b.add(LTISystemDiscrete(A, B, C, D, dt=dt, initialize_states=x0, name="sys"))
    b.connect(src.output_ports[0], sys.input_ports[0])
    d = b.build()
    assert sys.get_feedthrough() == []  # sampled output
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), recorded_signals={"y": sys.output_ports[0]})
    tk = np.arange(20) * dt
    u = np.stack([np.sin(tk), np.cos(3.0 * tk)], axis=1)
    _, y_ref, _ = scipy.signal.dlsim((A, B, C, D, dt), u, t=tk, x0=x0)
    np.testing.assert_allclose(_samples(res, "y", tk), y_ref, atol=1e-12)


def test_discrete_transfer_function_matches_lfilter():
    dt = 0.05
    num, den = [0.2, 0.1], [1.0, -1.2, 0.5]
    b = jx.DiagramBuilder()
    src = b.add(SourceBlock(lambda t: jnp.sin(4.0 * t) + 0.5, name="u"))
    tf = b.add(TransferFunctionDiscrete(dt, num, den, name="tf"))
    b.connect(src.output_ports[0], tf.input_ports[0])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), recorded_signals={"y": tf.output_ports[0]})
    tk = np.arange(40) * dt
    u = np.sin(4.0 * tk) + 0.5
    # H(z) = (0.2 z + 0.1)/(z^2 - 1.2 z + 0.5) = (0.2 z^-1 + 0.1 z^-2)/(1 - 1.2 z^-1 + 0.5 z^-2)
    y_ref = scipy.signal.lfilter([0.0, 0.2, 0.1], den, u)
    np.testing.assert_allclose(_samples(res, "y", tk), y_ref, atol=1e-12)
    assert np.ndim(res.outputs["y"][0]) == 0


def test_metadata_of_every_block():
    from jaxonomy.framework.metadata import get_block_info

    for cls in (LTISystem, TransferFunction, PID, Derivative, LTISystemDiscrete, TransferFunctionDiscrete):
        info = get_block_info(cls)
        assert info is not None and info.category == "control"
        assert info.summary and info.description and info.inputs and info.outputs
        block = cls(**info.example_args)  # every example builds
        assert block.input_ports and block.output_ports


def test_gradient_through_a_pid_gain_matches_central_differences():
    b = jx.DiagramBuilder()
    r = b.add(Constant(1.0, name="r"))
    err = b.add(ReduceBlock(2, lambda xs: xs[0] - xs[1], name="err"))
    pid = b.add(PID(kp=2.0, ki=1.0, kd=0.1, n=20.0, name="pid"))
    plant = b.add(LTISystem(-1.0, 1.0, 1.0, 0.0, name="plant"))
    b.connect(r.output_ports[0], err.input_ports[0])
    b.connect(plant.output_ports[0], err.input_ports[1])
    b.connect(err.output_ports[0], pid.input_ports[0])
    b.connect(pid.output_ports[0], plant.input_ports[0])
    d = b.build()
    ctx0 = d.create_context()
    opts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=50, rtol=1e-10, atol=1e-12)

    def final_output(kp):
        res = jx.simulate(d, ctx0.with_parameters({"pid.kp": kp}), (0.0, 2.0), options=opts)
        return res.context[plant.system_id].continuous_state[0]

    eps = 1e-5
    fd = (final_output(2.0 + eps) - final_output(2.0 - eps)) / (2 * eps)
    np.testing.assert_allclose(jax.grad(final_output)(2.0), fd, rtol=1e-6)
