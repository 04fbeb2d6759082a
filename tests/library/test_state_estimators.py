"""State estimators against independent references: a plain NumPy Kalman
recursion, SciPy's Riccati solvers, python-control, batch least squares,
matrix exponentials; and the nonlinear filters on a pendulum."""

from __future__ import annotations

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import (
    AugmentedStateEKF,
    ContinuousTimeInfiniteHorizonKalmanFilter,
    ExtendedKalmanFilter,
    InfiniteHorizonKalmanFilter,
    KalmanFilter,
    LTISystem,
    Luenberger,
    RecursiveLeastSquares,
    UnscentedKalmanFilter,
    catalog,
)
from jaxonomy.library.base import FeedthroughBlock, ReduceBlock, SourceBlock

DT = 0.1
RNG = np.random.default_rng(1234)


def table(values, name, dt=DT):
    """A source holding values[k] over [k dt, (k+1) dt)."""
    values = jnp.asarray(values)
    n = values.shape[0]
    return SourceBlock(lambda t: values[jnp.clip(jnp.floor(t / dt + 1e-6).astype(jnp.int64), 0, n - 1)], name=name)


def at_samples(res, key, n, dt=DT):
    """The recorded value just after each of the first n sample updates."""
    t = np.asarray(res.time)
    out = []
    for k in range(n):
        idx = np.nonzero(np.abs(t - k * dt) < 1e-9)[0]
        out.append(np.asarray(res.outputs[key])[idx[-1]])
    return np.array(out)


# -- linear filters on one data set ------------------------------------------------------
A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [-0.05, -0.2, 0.9]])
B = np.array([[0.0, 0.1], [0.1, 0.0], [0.0, 0.2]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
D = np.array([[0.0, 0.3], [0.1, 0.0]])
G = np.array([[0.0], [0.0], [1.0]])
Qw = np.array([[0.04]])
Rv = np.diag([0.01, 0.02])
K_STEPS = 60


def simulate_data():
    """x[k] = A x[k-1] + B a[k-1] + G w[k-1], y[k] = C x[k] + D a[k] + v[k]: a[k], the value the
    source has at t[k], is the input applied over [t[k], t[k+1])."""
    a = RNG.normal(size=(K_STEPS, 2))
    w = RNG.normal(size=(K_STEPS, 1)) * np.sqrt(Qw[0, 0])
    v = RNG.normal(size=(K_STEPS, 2)) * np.sqrt(np.diag(Rv))
    x = np.array([0.5, -0.2, 0.1])
    ys = []
    for k in range(K_STEPS):
        if k:
            x = A @ x + B @ a[k - 1] + G @ w[k - 1]
        ys.append(C @ x + D @ a[k] + v[k])
    return a, np.array(ys)


def numpy_kalman(a, y, x0, P0, gain=None):
    """The textbook recursion; with `gain` given, the fixed-gain (steady-state) filter."""
    x, P = x0.copy(), P0.copy()
    xs = []
    for k in range(len(y)):
        if k:
            x = A @ x + B @ a[k - 1]
            P = A @ P @ A.T + G @ Qw @ G.T
        if gain is None:
            K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rv)
            P = (np.eye(3) - K @ C) @ P
        else:
            K = gain
        x = x + K @ (y[k] - C @ x - D @ a[k])
        xs.append(x)
    return np.array(xs), P


@pytest.fixture(scope="module")
def linear_run():
    a, y = simulate_data()
    x0, P0 = np.zeros(3), np.eye(3)
    b = jx.DiagramBuilder()
    u_src = b.add(table(a, "u"))
    y_src = b.add(table(y, "y"))
    kf = b.add(KalmanFilter(DT, A, B, C, D, G, Qw, Rv, x0, P0, name="kf"))
    ih = b.add(InfiniteHorizonKalmanFilter(DT, A, B, C, D, G, Qw, Rv, x0, name="ih"))
    lu = b.add(Luenberger(DT, A, B, C, ih.K, D=D, x_hat_0=x0, name="lu"))
    for f in (kf, ih, lu):
        b.connect(u_src.output_ports[0], f.input_ports[0])
        b.connect(y_src.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, (K_STEPS - 0.5) * DT),
                      recorded_signals={"kf": kf.output_ports[0], "ih": ih.output_ports[0], "lu": lu.output_ports[0]})
    return a, y, kf, ih, res


def test_kalman_filter_matches_numpy_recursion_step_for_step(linear_run):
    a, y, kf, _, res = linear_run
    ref, P_ref = numpy_kalman(a, y, np.zeros(3), np.eye(3))
    got = at_samples(res, "kf", K_STEPS)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.context[kf.system_id].discrete_state["P_hat"], P_ref, atol=1e-10)
    # Before the first sample the output is the prior mean.
    assert np.allclose(res.outputs["kf"][0], 0.0) and np.isclose(res.time[0], 0.0)


def test_infinite_horizon_gain_matches_dare_and_dlqe(linear_run):
    a, y, _, ih, res = linear_run
    P = scipy.linalg.solve_discrete_are(A.T, C.T, G @ Qw @ G.T, Rv)
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rv)
    np.testing.assert_allclose(ih.K, K, rtol=1e-10, atol=1e-12)
    L, P_ctrl, _ = control.dlqe(A, G, C, Qw, Rv)  # predictor gain A K
    np.testing.assert_allclose(A @ ih.K, L, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ih.P, P_ctrl, rtol=1e-8, atol=1e-10)
    # Each measurement used once: the fixed-gain recursion, step for step.
    ref, _ = numpy_kalman(a, y, np.zeros(3), np.eye(3), gain=K)
    np.testing.assert_allclose(at_samples(res, "ih", K_STEPS), ref, atol=1e-10)
    # The time-varying filter's prior covariance converges to the DARE solution.
    P_k = np.eye(3)
    for _ in range(2000):
        P_post = P_k - P_k @ C.T @ np.linalg.solve(C @ P_k @ C.T + Rv, C @ P_k)
        P_k = A @ P_post @ A.T + G @ Qw @ G.T
    np.testing.assert_allclose(P_k, P, atol=1e-12)


def test_filters_predict_with_the_input_sampled_at_the_tick():
    """x[n+1|n] = A x[n|n] + B u[n] with u[n] = sin(0.3 n) from a Sine source: the filters equal the
    textbook recursion (time-varying and DARE gain); a recursion fed u[n+1] is far from them."""
    A2 = np.array([[1.0, 0.1], [0.0, 0.95]])
    B2, C2 = np.array([[0.005], [0.1]]), np.array([[1.0, 0.0]])
    G2, Q2, R2 = np.eye(2), 1e-3 * np.eye(2), np.array([[0.01]])
    n_steps = 80
    u = np.sin(0.3 * np.arange(n_steps + 1))
    rng = np.random.default_rng(7)
    x, y = np.array([0.2, -0.1]), []
    for k in range(n_steps):
        y.append(C2 @ x + 0.1 * rng.normal(size=1))
        x = A2 @ x + B2[:, 0] * u[k] + rng.normal(size=2) * np.sqrt(1e-3)
    y = np.array(y)
    P_dare = scipy.linalg.solve_discrete_are(A2.T, C2.T, G2 @ Q2 @ G2.T, R2)
    K_dare = P_dare @ C2.T @ np.linalg.inv(C2 @ P_dare @ C2.T + R2)

    def textbook(shift, gain=None):
        x, P, out = np.zeros(2), np.eye(2), []
        for k in range(n_steps):
            K = P @ C2.T @ np.linalg.inv(C2 @ P @ C2.T + R2) if gain is None else gain
            x = x + K @ (y[k] - C2 @ x)
            P = (np.eye(2) - K @ C2) @ P
            out.append(x)
            x = A2 @ x + B2[:, 0] * u[k + shift]
            P = A2 @ P @ A2.T + G2 @ Q2 @ G2.T
        return np.array(out)

    b = jx.DiagramBuilder()
    us = b.add(jx.library.Sine(frequency=0.3 / DT, name="u"))
    ys = b.add(table(y, "y"))
    kf = b.add(KalmanFilter(DT, A2, B2, C2, None, G2, Q2, R2, np.zeros(2), np.eye(2), name="kf"))
    ih = b.add(InfiniteHorizonKalmanFilter(DT, A2, B2, C2, None, G2, Q2, R2, np.zeros(2), name="ih"))
    for f in (kf, ih):
        b.connect(us.output_ports[0], f.input_ports[0])
        b.connect(ys.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, (n_steps - 0.5) * DT),
                      recorded_signals={"kf": kf.output_ports[0], "ih": ih.output_ports[0]})
    np.testing.assert_allclose(at_samples(res, "kf", n_steps), textbook(0), rtol=0, atol=1e-10)
    np.testing.assert_allclose(at_samples(res, "ih", n_steps), textbook(0, K_dare), rtol=0, atol=1e-10)
    assert np.abs(at_samples(res, "kf", n_steps) - textbook(1)).max() > 1e-2


def test_luenberger_with_the_kalman_gain_is_the_steady_state_filter(linear_run):
    _, _, _, _, res = linear_run
    np.testing.assert_allclose(res.outputs["lu"], res.outputs["ih"], atol=1e-12)


def test_luenberger_error_decays_with_the_observer_poles():
    Ad = np.array([[1.0, 0.1], [0.0, 1.0]])
    Bd = np.array([[0.005], [0.1]])
    Cd = np.array([[1.0, 0.0]])
    L = np.array([[0.6], [1.5]])
    x_true0 = np.array([1.0, -0.5])
    u = np.zeros((40, 1))
    xs = [x_true0]
    for _ in range(39):
        xs.append(Ad @ xs[-1])
    y = np.array([Cd @ x for x in xs])
    b = jx.DiagramBuilder()
    us, ys = b.add(table(u, "u")), b.add(table(y, "y"))
    obs = b.add(Luenberger(DT, Ad, Bd, Cd, L, name="obs"))
    b.connect(us.output_ports[0], obs.input_ports[0])
    b.connect(ys.output_ports[0], obs.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 3.95), recorded_signals={"x": obs.output_ports[0]})
    est = at_samples(res, "x", 40)
    M = (np.eye(2) - L @ Cd) @ Ad  # e[n] = (I - L C) A e[n-1], e[0] = (I - L C) e_prior
    e = (np.eye(2) - L @ Cd) @ x_true0
    for n in range(40):
        np.testing.assert_allclose(np.array(xs[n]) - est[n], e, atol=1e-10)
        e = M @ e


# -- continuous plants -----------------------------------------------------------------------
class Pendulum(jx.LeafSystem):
    """theta'' = -(g/l) sin(theta) - b theta' + u; output 0 is theta, output 1 the state."""

    def __init__(self, x0=(0.0, 0.0), g=9.81, l=1.0, b=0.2, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", g)
        self.declare_dynamic_parameter("l", l)
        self.declare_dynamic_parameter("b", b)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x0, jnp.float64), ode=self._ode)
        self.declare_output_port(lambda t, s, *u, **p: s.continuous_state[:1], requires_inputs=False)
        self.declare_output_port(lambda t, s, *u, **p: s.continuous_state, requires_inputs=False)

    def _ode(self, t, state, u, **p):
        th, w = state.continuous_state
        return jnp.array([w, -p["g"] / p["l"] * jnp.sin(th) - p["b"] * w + jnp.reshape(u, (-1,))[0]])


def test_for_continuous_plant_discretises_the_linearisation():
    plant = Pendulum(name="pend")
    kf = KalmanFilter.for_continuous_plant(plant, x_eq=np.zeros(2), u_eq=np.zeros(1), dt=DT, Q=np.eye(1) * 0.1,
                                           R=np.eye(1) * 0.01, G=np.array([[0.0], [1.0]]),
                                           discretization_method="zoh", name="kf")
    Ac = np.array([[0.0, 1.0], [-9.81, -0.2]])
    Bc = np.array([[0.0], [1.0]])
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(2), np.zeros((2, 1))), DT, method="zoh")
    np.testing.assert_allclose(kf.get_parameter("A"), Ad, atol=1e-12)
    np.testing.assert_allclose(kf.get_parameter("B"), Bd, atol=1e-12)
    np.testing.assert_allclose(kf.get_parameter("C"), [[1.0, 0.0]])
    euler = KalmanFilter.for_continuous_plant(plant, np.zeros(2), np.zeros(1), DT, name="kfe")
    np.testing.assert_allclose(euler.get_parameter("A"), np.eye(2) + DT * Ac, atol=1e-12)
    # Continuous noise intensity: Van Loan's integral, checked against a fine quadrature.
    vl = KalmanFilter.for_continuous_plant(plant, np.zeros(2), np.zeros(1), DT, Q=[[0.3]], G=[[0.0], [1.0]],
                                           discretization_method="zoh", discretized_noise=True, name="kfv")
    taus = np.linspace(0.0, DT, 2001)
    W = Bc @ [[0.3]] @ Bc.T
    vals = np.array([scipy.linalg.expm(Ac * s) @ W @ scipy.linalg.expm(Ac * s).T for s in taus])
    np.testing.assert_allclose(vl.get_parameter("G") @ vl.get_parameter("Q") @ vl.get_parameter("G").T,
                               scipy.integrate.trapezoid(vals, taus, axis=0), rtol=1e-6, atol=1e-12)
    ih = InfiniteHorizonKalmanFilter.for_continuous_plant(plant, np.zeros(2), np.zeros(1), DT, name="ih")
    np.testing.assert_allclose(ih.get_parameter("A"), Ad, atol=1e-12)  # 'zoh' by default
    with pytest.raises(ParameterError, match="discretization_method='tustin'"):
        KalmanFilter.for_continuous_plant(plant, np.zeros(2), np.zeros(1), DT, discretization_method="tustin")


def test_global_filter_tracks_a_pendulum_near_an_offset_operating_point():
    # Linearised about theta = 0.4 under the torque that holds it there; the plant swings about that point.
    th_eq = 0.4
    u_eq = 9.81 * np.sin(th_eq)
    plant_model = Pendulum(name="model")
    kf = KalmanFilter.global_filter_for_continuous_plant(
        plant_model, x_eq=[th_eq, 0.0], u_eq=[u_eq], dt=0.02, Q=[[1e-4]], R=[[1e-4]], G=[[0.0], [1.0]],
        x_hat_0=[th_eq, 0.0], P_hat_0=np.eye(2) * 0.1, discretization_method="zoh", name="kf")
    b = jx.DiagramBuilder()
    plant = b.add(Pendulum(x0=(th_eq + 0.05, 0.0), name="plant"))
    u = b.add(SourceBlock(lambda t: jnp.array([u_eq]), name="u"))
    f = b.add(kf)
    b.connect(u.output_ports[0], plant.input_ports[0])
    b.connect(u.output_ports[0], f.input_ports[0])
    b.connect(plant.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 3.0),
                      recorded_signals={"x": plant.output_ports[1], "x_hat": f.output_ports[0]})
    # Compare at the samples (the estimate is held in between, the plant moves on).
    err = np.abs(at_samples(res, "x", 150, 0.02) - at_samples(res, "x_hat", 150, 0.02))[50:]
    assert err[:, 0].max() < 5e-4 and err[:, 1].max() < 5e-3, err.max(axis=0)
    np.testing.assert_allclose(kf.get_parameter("x_eq"), [th_eq, 0.0])
    np.testing.assert_allclose(kf.get_parameter("y_eq"), [th_eq], atol=1e-12)
    np.testing.assert_allclose(kf.get_parameter("c"), 0.0, atol=1e-12)  # an equilibrium: no drift


def test_continuous_time_filter_gain_and_error_dynamics():
    Ac = np.array([[0.0, 1.0], [-2.0, -0.3]])
    Bc = np.array([[0.0], [1.0]])
    Cc = np.array([[1.0, 0.0]])
    Gc = np.array([[0.0], [1.0]])
    Q, R = np.array([[0.5]]), np.array([[0.05]])
    f = ContinuousTimeInfiniteHorizonKalmanFilter(Ac, Bc, Cc, np.zeros((1, 1)), Gc, Q, R, name="kb")
    L_ref, P_ref, _ = control.lqe(Ac, Gc, Cc, Q, R)
    np.testing.assert_allclose(f.L, L_ref, rtol=1e-8)
    np.testing.assert_allclose(f.P, P_ref, rtol=1e-8)
    b = jx.DiagramBuilder()
    plant = b.add(LTISystem(Ac, Bc, np.eye(2), np.zeros((2, 1)), initialize_states=[1.0, 0.0], name="plant"))
    meas = b.add(FeedthroughBlock(lambda x: x[:1], name="meas"))
    u = b.add(SourceBlock(lambda t: jnp.array([jnp.sin(t)]), name="u"))
    kb = b.add(f)
    b.connect(u.output_ports[0], plant.input_ports[0])
    b.connect(plant.output_ports[0], meas.input_ports[0])
    b.connect(u.output_ports[0], kb.input_ports[0])
    b.connect(meas.output_ports[0], kb.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    e_final = res.context[plant.system_id].continuous_state - res.context[kb.system_id].continuous_state
    e_ref = scipy.linalg.expm((Ac - L_ref @ Cc) * 2.0) @ np.array([1.0, 0.0])
    np.testing.assert_allclose(e_final, e_ref, atol=1e-7)


# -- nonlinear filters on a noisy pendulum ------------------------------------------------------
PEND_DT = 0.05
NOISE_STD = 0.05


@pytest.fixture(scope="module")
def pendulum_run():
    n = int(10.0 / PEND_DT) + 2
    v = RNG.normal(size=(n, 1)) * NOISE_STD
    plant_model = Pendulum(name="model")
    common = dict(G_func=lambda t: np.array([[0.0], [1.0]]), Q_func=lambda t: np.array([[1e-3]]),
                  R_func=lambda t: np.array([[NOISE_STD**2]]), x_hat_0=np.array([0.3, 0.0]),
                  P_hat_0=np.diag([1.0, 1.0]), discretization_method="rk4")
    ekf = ExtendedKalmanFilter.for_continuous_plant(plant_model, PEND_DT, name="ekf", **common)
    ukf = UnscentedKalmanFilter.for_continuous_plant(plant_model, PEND_DT, name="ukf", **common)
    ukf2 = UnscentedKalmanFilter(PEND_DT, ekf._forward, ekf._observation, np.array([[0.0], [1.0]]),
                                 np.array([[1e-3]]), np.array([[NOISE_STD**2]]), np.array([0.3, 0.0]), np.eye(2),
                                 alpha=0.5, beta=2.0, kappa=1.0, name="ukf2")
    b = jx.DiagramBuilder()
    plant = b.add(Pendulum(x0=(1.0, 0.0), name="plant"))
    u = b.add(SourceBlock(lambda t: jnp.array([0.5 * jnp.sin(1.3 * t)]), name="u"))
    noise = b.add(table(v, "noise", PEND_DT))
    y = b.add(ReduceBlock(2, lambda ins: ins[0] + ins[1], name="y"))
    b.connect(u.output_ports[0], plant.input_ports[0])
    b.connect(plant.output_ports[0], y.input_ports[0])
    b.connect(noise.output_ports[0], y.input_ports[1])
    for f in (ekf, ukf, ukf2):
        b.add(f)
        b.connect(u.output_ports[0], f.input_ports[0])
        b.connect(y.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, 10.0),
                      recorded_signals={"x": plant.output_ports[1], "ekf": ekf.output_ports[0],
                                        "ukf": ukf.output_ports[0], "ukf2": ukf2.output_ports[0]})
    return res


@pytest.mark.parametrize("key", ["ekf", "ukf", "ukf2"])
def test_nonlinear_filters_estimate_the_pendulum_angle(pendulum_run, key):
    res = pendulum_run
    n = int(round(10.0 / PEND_DT))
    err = (at_samples(res, key, n, PEND_DT) - at_samples(res, "x", n, PEND_DT))[int(2.0 / PEND_DT):]
    rms_angle = np.sqrt(np.mean(err[:, 0] ** 2))
    rms_rate = np.sqrt(np.mean(err[:, 1] ** 2))
    # Measurement noise is 0.05 rad; the filters must do well below it.
    assert rms_angle < 0.02, rms_angle
    assert rms_rate < 0.1, rms_rate
    # And the initial error (0.7 rad) was real: the first estimate is far off.
    assert abs(res.outputs[key][0, 0] - res.outputs["x"][0, 0]) > 0.5


def test_ekf_with_a_linear_model_is_the_kalman_filter(linear_run):
    a, y, _, _, res_kf = linear_run
    ops = dict(Q=Qw, R=Rv, x_hat_0=np.zeros(3), P_hat_0=np.eye(3), G=G)
    ekf = ExtendedKalmanFilter.from_operators(DT, lambda x, u: A @ x + B @ u, lambda x, u: C @ x + D @ u,
                                              name="ekf", **ops)
    pred = ExtendedKalmanFilter.from_operators(DT, lambda x, u: A @ x + B @ u, lambda x, u: C @ x + D @ u,
                                               is_feedthrough=False, name="pred", **ops)
    b = jx.DiagramBuilder()
    us, ys = b.add(table(a, "u")), b.add(table(y, "y"))
    for f in (ekf, pred):
        b.add(f)
        b.connect(us.output_ports[0], f.input_ports[0])
        b.connect(ys.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, (K_STEPS - 0.5) * DT),
                      recorded_signals={"x": ekf.output_ports[0], "pred": pred.output_ports[0]})
    ref, _ = numpy_kalman(a, y, np.zeros(3), np.eye(3))
    np.testing.assert_allclose(at_samples(res, "x", K_STEPS), ref, atol=1e-10)
    # is_feedthrough=False outputs the prediction x_hat[n|n-1], made without y[n].
    prior = np.vstack([np.zeros(3), ref[:-1] @ A.T + a[:-1] @ B.T])
    np.testing.assert_allclose(at_samples(res, "pred", K_STEPS), prior, atol=1e-10)


# -- parameter estimation ------------------------------------------------------------------------
def test_recursive_least_squares_equals_batch_least_squares():
    n_steps = 80
    theta = np.array([1.5, -0.7, 0.3])
    t = np.arange(n_steps) * DT
    phi = np.stack([np.sin(t), np.cos(2 * t), np.ones_like(t)], axis=1)
    y = phi @ theta + 0.01 * RNG.normal(size=n_steps)
    P0 = 100.0 * np.eye(3)
    lam = 0.97
    b = jx.DiagramBuilder()
    ps, ys = b.add(table(phi, "phi")), b.add(table(y, "y"))
    rls = b.add(RecursiveLeastSquares(DT, 3, P_0=P0, name="rls"))
    rlf = b.add(RecursiveLeastSquares(DT, 3, P_0=P0, forgetting_factor=lam, name="rlf"))
    for r in (rls, rlf):
        b.connect(ps.output_ports[0], r.input_ports[0])
        b.connect(ys.output_ports[0], r.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, (n_steps - 0.5) * DT),
                      recorded_signals={"theta": rls.output_ports[0], "err": rls.output_ports[2],
                                        "theta_f": rlf.output_ports[0]})
    # RLS with prior (0, P0) is regularised batch least squares, exactly.
    ref = np.linalg.solve(phi.T @ phi + np.linalg.inv(P0), phi.T @ y)
    np.testing.assert_allclose(res.outputs["theta"][-1], ref, atol=1e-9)
    np.testing.assert_allclose(res.outputs["theta"][-1], theta, atol=0.01)
    # With forgetting: exponentially weighted least squares.
    w = lam ** np.arange(n_steps - 1, -1, -1)
    ref_f = np.linalg.solve(phi.T @ (w[:, None] * phi) + lam**n_steps * np.linalg.inv(P0), phi.T @ (w * y))
    np.testing.assert_allclose(res.outputs["theta_f"][-1], ref_f, atol=1e-9)
    # The prediction error is a priori: at the first sample it is y[0] itself.
    np.testing.assert_allclose(at_samples(res, "err", 1)[0], [y[0]], atol=1e-12)
    P = res.context[rls.system_id].discrete_state["P"]
    np.testing.assert_allclose(P, np.linalg.inv(phi.T @ phi + np.linalg.inv(P0)), atol=1e-9)


def test_augmented_state_ekf_recovers_an_unknown_pole():
    a_true, n_steps = 0.85, 150
    u = RNG.normal(size=(n_steps, 1))
    x, ys = 0.0, []
    for k in range(n_steps):
        if k:
            x = a_true * x + u[k - 1, 0]
        ys.append([x + 0.02 * RNG.normal()])
    f = AugmentedStateEKF(DT, 1, 1, lambda x, u, th: th * x + u, lambda x, u, th: x, np.eye(1), np.eye(1) * 1e-6,
                          np.eye(1) * 1e-8, np.eye(1) * 4e-4, np.zeros(1), np.eye(1), np.array([0.3]),
                          np.eye(1), name="aug")
    b = jx.DiagramBuilder()
    us, yv = b.add(table(u, "u")), b.add(table(np.array(ys), "y"))
    b.add(f)
    b.connect(us.output_ports[0], f.input_ports[0])
    b.connect(yv.output_ports[0], f.input_ports[1])
    d = b.build()
    res = jx.simulate(d, d.create_context(), (0.0, (n_steps - 0.5) * DT),
                      recorded_signals={"x": f.output_ports[0], "theta": f.output_ports[1]})
    assert abs(res.outputs["theta"][-1, 0] - a_true) < 0.01
    assert abs(res.outputs["x"][-1, 0] - x) < 0.05


# -- errors and metadata ---------------------------------------------------------------------------
def test_errors_name_the_block_and_the_parameter():
    with pytest.raises(ParameterError, match=r"KalmanFilter 'k': P_hat_0 has shape \(3, 3\); expected \(2, 2\)"):
        KalmanFilter(0.1, np.eye(2), np.ones((2, 1)), P_hat_0=np.eye(3), name="k")
    with pytest.raises(ParameterError, match=r"KalmanFilter 'k': dt=0 must be a positive sample period"):
        KalmanFilter(0, np.eye(2), np.ones((2, 1)), name="k")
    with pytest.raises(ParameterError,
                       match=r"UnscentedKalmanFilter 'u': alpha=0.1, kappa=-1.0 give n \+ lambda = 0.0 <= 0"):
        UnscentedKalmanFilter(0.1, lambda x, u: x, lambda x, u: x, np.eye(1), np.eye(1), np.eye(1), np.zeros(1),
                              np.eye(1), alpha=0.1, kappa=-1.0, name="u")
    with pytest.raises(ParameterError, match="forgetting_factor=1.5 must be in"):
        RecursiveLeastSquares(0.1, 2, forgetting_factor=1.5)
    with pytest.raises(ParameterError, match="forward must be a function"):
        ExtendedKalmanFilter(0.1, None, lambda x, u: x, np.eye(1), np.eye(1), np.eye(1), np.zeros(1), np.eye(1))
    with pytest.raises(ParameterError, match="DARE has no stabilising solution"):
        InfiniteHorizonKalmanFilter(0.1, np.array([[2.0]]), None, C=np.zeros((1, 1)), G=np.zeros((1, 1)))


def test_catalog_documents_every_estimator():
    blocks = catalog("estimation")
    for name in ("KalmanFilter", "InfiniteHorizonKalmanFilter", "ContinuousTimeInfiniteHorizonKalmanFilter",
                 "ExtendedKalmanFilter", "UnscentedKalmanFilter", "RecursiveLeastSquares", "AugmentedStateEKF",
                 "Luenberger"):
        info = blocks[name]
        assert info.summary and all(p.description for p in info.parameters)
        assert [p.name for p in info.inputs][:2] in (["u", "y"], ["phi", "y"])
    assert not blocks["ExtendedKalmanFilter"].mcp and blocks["KalmanFilter"].mcp
    # The examples with default-free arguments build.
    for name in ("KalmanFilter", "InfiniteHorizonKalmanFilter", "RecursiveLeastSquares", "Luenberger"):
        blocks[name].cls(**blocks[name].example_args)


def test_gradients_through_the_filters_match_finite_differences(linear_run):
    a, y, _, _, _ = linear_run
    n = 20
    b = jx.DiagramBuilder()
    us, ys = b.add(table(a[:n], "u")), b.add(table(y[:n], "y"))
    kf = b.add(KalmanFilter(DT, A, B, C, D, G, Qw, Rv, np.zeros(3), np.eye(3), name="kf"))
    rls = b.add(RecursiveLeastSquares(DT, 2, forgetting_factor=0.9, name="rls"))
    phi = b.add(FeedthroughBlock(lambda u: u[:2], name="phi"))
    y0 = b.add(FeedthroughBlock(lambda v: v[0], name="y0"))
    b.connect(us.output_ports[0], kf.input_ports[0])
    b.connect(ys.output_ports[0], kf.input_ports[1])
    b.connect(us.output_ports[0], phi.input_ports[0])
    b.connect(ys.output_ports[0], y0.input_ports[0])
    b.connect(phi.output_ports[0], rls.input_ports[0])
    b.connect(y0.output_ports[0], rls.input_ports[1])
    d = b.build()
    opts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=100)

    def loss(theta):
        ctx = d.create_context()
        ctx[kf.system_id].parameters["R"] = jnp.diag(theta[:2])
        ctx[rls.system_id].parameters["forgetting_factor"] = theta[2]
        res = jx.simulate(d, ctx, (0.0, (n - 0.5) * DT), options=opts)
        x = res.context[kf.system_id].discrete_state["x_hat"]
        th = res.context[rls.system_id].discrete_state["theta"]
        return jnp.sum(x**2) + jnp.sum(th**2)

    theta = jnp.array([0.01, 0.02, 0.9])
    g = jax.jit(jax.grad(loss))(theta)
    f = jax.jit(loss)
    for i in range(3):
        e = jnp.zeros(3).at[i].set(1e-6)
        fd = (f(theta + e) - f(theta - e)) / 2e-6
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)
    assert np.all(np.abs(np.asarray(g)) > 1e-4)
