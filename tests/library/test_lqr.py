"""LQR family against python-control and SciPy, and in closed loop."""

from __future__ import annotations

import control
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import jaxonomy as jx
from jaxonomy.analysis import discretize, linearize
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import (
    DiscreteTimeLinearQuadraticRegulator,
    FiniteHorizonLinearQuadraticRegulator,
    LinearQuadraticGaussian,
    LinearQuadraticRegulator,
    LTISystem,
)

PLANTS = {
    "double_integrator": (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])),
    "pendulum_upright": (np.array([[0.0, 1.0], [9.81, -0.1]]), np.array([[0.0], [1.0]])),
    "mimo": (np.array([[0.0, 1.0, 0.0], [-1.0, -0.2, 0.5], [0.3, 0.0, -2.0]]),
             np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
}


def _weights(n, m):
    Q = np.diag(np.arange(1.0, n + 1.0))
    R = 0.5 * np.eye(m) + 0.1 * np.ones((m, m))
    return Q, R


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_lqr_gain_matches_python_control(name):
    A, B = PLANTS[name]
    Q, R = _weights(A.shape[0], B.shape[1])
    block = LinearQuadraticRegulator(A, B, Q, R, name="lqr")
    K, S, _ = control.lqr(A, B, Q, R)
    np.testing.assert_allclose(block.K, K, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(block.P, S, rtol=1e-8, atol=1e-10)
    x = np.arange(1.0, A.shape[0] + 1.0)
    block.input_ports[0].fix_value(x)
    u = block.output_ports[0].eval(block.create_context())
    np.testing.assert_allclose(u, -K @ x, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_dlqr_gain_matches_python_control(name):
    A, B = PLANTS[name]
    sysd = control.c2d(control.ss(A, B, np.eye(A.shape[0]), 0), 0.05)
    Q, R = _weights(A.shape[0], B.shape[1])
    block = DiscreteTimeLinearQuadraticRegulator(sysd.A, sysd.B, Q, R, dt=0.05, name="dlqr")
    K, S, _ = control.dlqr(sysd.A, sysd.B, Q, R)
    np.testing.assert_allclose(block.K, K, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(block.P, S, rtol=1e-8, atol=1e-10)


def _loop(plant, controller):
    b = jx.DiagramBuilder()
    b.add(plant, controller)
    b.connect(plant.output_ports[0], controller.input_ports[0])
    b.connect(controller.output_ports[0], plant.input_ports[0])
    return b.build()


def test_readme_double_integrator_snippet_drives_the_state_to_zero():
    A, B = jnp.array([[0., 1.], [0., 0.]]), jnp.array([[0.], [1.]])
    C, D = jnp.eye(2), jnp.zeros((2, 1))
    Q, R = jnp.eye(2), jnp.array([[1.]])
    builder = jx.DiagramBuilder()
    plant = builder.add(jx.library.LTISystem(A, B, C, D, initialize_states=jnp.array([1.0, 0.0])))
    controller = builder.add(jx.library.LinearQuadraticRegulator(A, B, Q, R))
    builder.connect(plant.output_ports[0], controller.input_ports[0])
    builder.connect(controller.output_ports[0], plant.input_ports[0])
    diagram = builder.build()
    results = jx.simulate(diagram, diagram.create_context(), (0.0, 10.0),
                          recorded_signals={"x": plant.output_ports[0], "u": controller.output_ports[0]})
    x = results.outputs["x"]
    assert x.shape[1] == 2
    # Closed-loop poles -0.866 +- 0.5j: |x(10)| ~ exp(-8.66) ~ 2e-4.
    assert np.linalg.norm(x[-1]) < 1e-3
    K = np.asarray(controller.K)
    np.testing.assert_allclose(results.outputs["u"], -(x @ K.T), atol=1e-12)


def test_readme_pendulum_snippet_drives_the_state_to_zero():
    from jaxonomy.library import LinearQuadraticRegulator, LTISystem

    g, L, m = 9.81, 1.0, 1.0
    A = jnp.array([[0, 1], [g / L, 0]])
    B = jnp.array([[0], [1 / (m * L**2)]])
    C, D = jnp.eye(2), jnp.zeros((2, 1))
    Q = jnp.diag(jnp.array([10.0, 1.0]))
    R = jnp.array([[0.1]])
    builder = jx.DiagramBuilder()
    plant = builder.add(LTISystem(A, B, C, D, name="pendulum"))
    controller = builder.add(LinearQuadraticRegulator(A, B, Q, R, name="lqr"))
    builder.connect(plant.output_ports[0], controller.input_ports[0])
    builder.connect(controller.output_ports[0], plant.input_ports[0])
    diagram = builder.build()
    context = diagram.create_context()
    context = context.with_subcontext(
        plant.system_id,
        context[plant.system_id].with_continuous_state(jnp.array([jnp.pi / 12, 0.0])),
    )
    results = jx.simulate(diagram, context, (0.0, 5.0), recorded_signals={"x": plant.output_ports[0]})
    x = results.outputs["x"]
    np.testing.assert_allclose(x[0], [np.pi / 12, 0.0])
    assert np.linalg.norm(x[-1]) < 1e-3 * np.pi / 12


class CartPole(jx.LeafSystem):
    """Cart (mass M) with a pole (point mass m at length l); theta = 0 is upright; input: force on the cart."""

    def __init__(self, M=1.0, m=0.2, l=0.5, g=9.81, x0=(0.0, 0.0, 0.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        for k, v in dict(M=M, m=m, l=l, g=g).items():
            self.declare_dynamic_parameter(k, v)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x0, dtype=jnp.float64), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, force, M, m, l, g):
        _, th, v, w = state.continuous_state
        F = jnp.reshape(force, ())
        s, c = jnp.sin(th), jnp.cos(th)
        acc = (F + m * s * (l * w**2 - g * c)) / (M + m * s**2)
        alpha = (g * s - acc * c) / l
        return jnp.array([v, w, acc, alpha])


def test_lqr_stabilises_a_cartpole_from_a_ten_degree_tilt():
    plant = CartPole(name="cartpole")
    lin = linearize(plant, plant.create_context(), u0=jnp.zeros(1))
    Q, R = np.diag([1.0, 10.0, 1.0, 1.0]), np.array([[0.1]])
    lqr = LinearQuadraticRegulator(lin.A, lin.B, Q, R, name="lqr")
    d = _loop(plant, lqr)
    ctx = d.create_context()
    x0 = jnp.array([0.0, np.deg2rad(10.0), 0.0, 0.0])
    ctx = ctx.with_subcontext(plant.system_id, ctx[plant.system_id].with_continuous_state(x0))
    res = jx.simulate(d, ctx, (0.0, 10.0), recorded_signals={"x": plant.output_ports[0]})
    x = res.outputs["x"]
    assert np.max(np.abs(x[:, 1])) <= np.deg2rad(10.0) + 1e-9  # never tips further
    assert np.linalg.norm(x[-1]) < 1e-3
    assert linearize(d, ctx, inputs=[], outputs=[]).is_stable()  # closed loop at upright


def test_discrete_lqr_on_a_sampled_continuous_plant():
    dt = 0.1
    A, B = PLANTS["double_integrator"]
    Q, R = np.eye(2), np.array([[1.0]])
    sysd = discretize((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    plant = LTISystem(A, B, np.eye(2), np.zeros((2, 1)), initialize_states=[1.0, -0.5], name="plant")
    dlqr = DiscreteTimeLinearQuadraticRegulator(sysd.A, sysd.B, Q, R, dt=dt, name="dlqr")
    d = _loop(plant, dlqr)
    res = jx.simulate(d, d.create_context(), (0.0, 3.0), options=jx.SimulatorOptions(rtol=1e-11, atol=1e-12),
                      recorded_signals={"x": plant.output_ports[0]})
    Acl = sysd.A - sysd.B @ dlqr.K
    tk = np.arange(30) * dt
    idx = [np.flatnonzero(res.time <= t + 1e-12)[-1] for t in tk]
    expected = np.stack([np.linalg.matrix_power(Acl, k) @ np.array([1.0, -0.5]) for k in range(30)])
    np.testing.assert_allclose(res.outputs["x"][idx], expected, atol=1e-8)


def test_lqg_gains_and_separation_principle():
    A = np.array([[0.0, 1.0], [2.0, -0.5]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.0]])
    D = np.zeros((1, 1))
    G = np.array([[0.0], [1.0]])
    Qn, Rn, Qc, Rc = np.array([[0.5]]), np.array([[0.01]]), np.diag([5.0, 1.0]), np.array([[0.2]])
    lqg = LinearQuadraticGaussian(A, B, C, D, Qn, Rn, Qc, Rc, G=G, x_hat_0=[0.0, 0.0], name="lqg")
    K, _, _ = control.lqr(A, B, Qc, Rc)
    L, P, _ = control.lqe(A, G, C, Qn, Rn)
    np.testing.assert_allclose(lqg.K, K, rtol=1e-8)
    np.testing.assert_allclose(lqg.L, L, rtol=1e-8)
    np.testing.assert_allclose(lqg.Pe, P, rtol=1e-8)

    plant = LTISystem(A, B, C, D, initialize_states=[0.3, 0.0], name="plant")
    d = _loop(plant, lqg)
    closed = linearize(d, inputs=[], outputs=[])
    expected = np.concatenate([np.linalg.eigvals(A - B @ K), np.linalg.eigvals(A - L @ C)])
    np.testing.assert_allclose(np.sort_complex(closed.eigenvalues()), np.sort_complex(expected), atol=1e-9)
    res = jx.simulate(d, d.create_context(), (0.0, 10.0), recorded_signals={"y": plant.output_ports[0]})
    assert abs(res.outputs["y"][-1]) < 1e-4


def _riccati_reference(A, B, Qf, Q_of_t, R, t0, tf, times):
    """-S' = Q + SA + A'S - S B R^-1 B' S, S(tf) = Qf, integrated backwards with solve_ivp."""
    n = A.shape[0]
    Rinv = np.linalg.inv(R)

    def rhs(t, s):
        S = s.reshape(n, n)
        return -(Q_of_t(t) + S @ A + A.T @ S - S @ B @ Rinv @ B.T @ S).ravel()

    sol = scipy.integrate.solve_ivp(rhs, (tf, t0), Qf.ravel(), rtol=1e-12, atol=1e-12, dense_output=True,
                                    method="DOP853")
    return [sol.sol(t).reshape(n, n) for t in times]


def test_finite_horizon_riccati_solution_and_long_horizon_limit():
    A, B = PLANTS["pendulum_upright"]
    plant = LTISystem(A, B, np.eye(2), np.zeros((2, 1)), name="plant")
    R = np.array([[0.5]])
    Qf = np.diag([2.0, 0.5])

    def Q(t):
        return (1.0 + 0.5 * jnp.sin(t)) * jnp.eye(2)

    fh = FiniteHorizonLinearQuadraticRegulator(0.0, 3.0, plant, Qf, Q, R, name="fh")
    times = [0.0, 0.7, 1.9, 2.8, 3.0]
    refs = _riccati_reference(A, B, Qf, lambda t: (1.0 + 0.5 * np.sin(t)) * np.eye(2), R, 0.0, 3.0, times)
    for t, S_ref in zip(times, refs):
        S, s = fh.riccati(t)
        np.testing.assert_allclose(S, S_ref, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(s, 0.0, atol=1e-12)
        np.testing.assert_allclose(fh.gain(t), np.linalg.solve(R, B.T @ S_ref), rtol=1e-7, atol=1e-8)

    Qc = np.eye(2)
    long = FiniteHorizonLinearQuadraticRegulator(0.0, 20.0, plant, np.zeros((2, 2)), Qc, R, name="long")
    K_inf, _, _ = control.lqr(A, B, Qc, R)
    np.testing.assert_allclose(long.gain(0.0), K_inf, rtol=1e-7)


class _CostPlant(jx.LeafSystem):
    """x' = A x + B u with an extra state J' = x'Qx + u'Ru accumulating the LQR cost."""

    def __init__(self, A, B, Q, R, x0, **kwargs):
        super().__init__(**kwargs)
        self.A, self.B, self.Q, self.R = (jnp.asarray(M) for M in (A, B, Q, R))
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.concatenate([jnp.asarray(x0), jnp.zeros(1)]),
                                      ode=self._ode)
        self.declare_output_port(lambda t, s, *u: s.continuous_state[:-1], requires_inputs=False)
        self.declare_output_port(lambda t, s, *u: s.continuous_state[-1], requires_inputs=False)

    def _ode(self, time, state, u, **params):
        x = state.continuous_state[:-1]
        u = jnp.reshape(u, (self.B.shape[1],))
        return jnp.concatenate([self.A @ x + self.B @ u, (x @ self.Q @ x + u @ self.R @ u)[None]])


def test_finite_horizon_lqr_achieves_the_optimal_cost_in_closed_loop():
    A, B = PLANTS["mimo"]
    Q, R = _weights(3, 2)
    Qf = np.eye(3)
    x0 = np.array([1.0, -0.5, 0.3])
    nominal = LTISystem(A, B, np.eye(3), np.zeros((3, 2)), name="nominal")
    fh = FiniteHorizonLinearQuadraticRegulator(0.0, 2.0, nominal, Qf, Q, R, name="fh")
    plant = _CostPlant(A, B, Q, R, x0, name="plant")
    d = _loop(plant, fh)
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    xJ = np.asarray(res.context[plant.system_id].continuous_state)
    achieved = xJ[-1] + xJ[:-1] @ Qf @ xJ[:-1]
    S0, _ = fh.riccati(0.0)
    np.testing.assert_allclose(achieved, x0 @ np.asarray(S0) @ x0, rtol=1e-7)


def test_finite_horizon_tracking_term_matches_the_augmented_riccati_equation():
    A, B = PLANTS["pendulum_upright"]
    plant = LTISystem(A, B, np.eye(2), np.zeros((2, 1)), name="plant")
    Q, R, Qf = np.diag([3.0, 1.0]), np.array([[0.4]]), np.diag([1.0, 1.0])
    xd = np.array([0.2, 0.0])
    fh = FiniteHorizonLinearQuadraticRegulator(0.0, 2.0, plant, Qf, Q, R, func_x_d=lambda t: jnp.asarray(xd),
                                               name="fh")
    # z = [x; 1]: the cost (x - xd)'Q(x - xd) is z'Qa z; the top-right block of Sa is s.
    T = np.hstack([np.eye(2), -xd[:, None]])
    Aa = np.block([[A, np.zeros((2, 1))], [np.zeros((1, 3))]])
    Ba = np.vstack([B, np.zeros((1, 1))])
    ref = _riccati_reference(Aa, Ba, T.T @ Qf @ T, lambda t: T.T @ Q @ T, R, 0.0, 2.0, [0.0, 1.0])
    for t, Sa in zip([0.0, 1.0], ref):
        S, s = fh.riccati(t)
        np.testing.assert_allclose(S, Sa[:2, :2], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(s, Sa[:2, 2], rtol=1e-7, atol=1e-9)


def test_lqr_errors_name_the_block_and_the_problem():
    A, B = PLANTS["double_integrator"]
    with pytest.raises(ParameterError, match="LinearQuadraticRegulator 'k': R must be positive definite"):
        LinearQuadraticRegulator(A, B, np.eye(2), np.array([[0.0]]), name="k")
    with pytest.raises(ParameterError, match=r"Q has shape \(3, 3\)"):
        LinearQuadraticRegulator(A, B, np.eye(3), np.array([[1.0]]), name="k")
    with pytest.raises(ParameterError, match="no stabilising solution"):
        LinearQuadraticRegulator(np.eye(2), np.array([[1.0], [0.0]]), np.eye(2), np.array([[1.0]]), name="k")


def test_metadata_of_the_regulators():
    from jaxonomy.framework.metadata import get_block_info

    for cls in (LinearQuadraticRegulator, DiscreteTimeLinearQuadraticRegulator, LinearQuadraticGaussian):
        info = get_block_info(cls)
        assert info.category == "control" and info.mcp
        block = cls(**info.example_args)
        assert block.output_ports[0].name == "out_0"
    info = get_block_info(FiniteHorizonLinearQuadraticRegulator)
    assert not info.mcp  # needs a plant and Python functions
