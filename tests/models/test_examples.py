"""Example models against SciPy's solve_ivp (DOP853 at tight tolerance) and analytic facts.

The reference right-hand sides are written here again, independently of the
models; the mechanical ones (CartPole, Acrobot) are derived from their
Lagrangians by automatic differentiation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.models import (
    Acrobot,
    ArenstorfOrbit,
    BouncingBall,
    CartPole,
    FitzHughNagumo,
    LotkaVolterra,
    Lorenz,
    Pendulum,
    PlanarQuadrotor,
    VanDerPol,
)

TIGHT = jx.SimulatorOptions(rtol=1e-11, atol=1e-12)


def simulate(model, t_end, u=None, x0=None, options=TIGHT):
    if u is not None:
        model.input_ports[0].fix_value(jnp.asarray(u, float))
    ctx = model.create_context()
    if x0 is not None:
        ctx = ctx.with_continuous_state(jnp.asarray(x0, float))
    res = jx.simulate(model, ctx, (0.0, t_end), options=options, recorded_signals={"x": model.output_ports[0]})
    return res.time, np.asarray(res.outputs["x"]), res


def reference(f, x0, t):
    sol = solve_ivp(f, (0.0, t[-1]), np.asarray(x0, float), method="DOP853", rtol=1e-12, atol=1e-13,
                    t_eval=t)
    assert sol.success
    return sol.y.T


def lagrangian_rhs(lagrangian, generalized_force):
    """x' for x = [q, q'] from L(q, q') by the Euler-Lagrange equations (via jax)."""
    @jax.jit
    def f(x):
        n = x.size // 2
        q, qd = x[:n], x[n:]
        M = jax.hessian(lagrangian, argnums=1)(q, qd)
        dL_dq = jax.grad(lagrangian, argnums=0)(q, qd)
        mixed = jax.jacfwd(jax.grad(lagrangian, argnums=1), argnums=0)(q, qd)
        qdd = jnp.linalg.solve(M, dL_dq - mixed @ qd + generalized_force(q, qd))
        return jnp.concatenate([qd, qdd])

    return lambda t, x: np.asarray(f(jnp.asarray(x)))


@pytest.mark.parametrize("case", ["pendulum", "vanderpol", "lotka", "fitzhugh", "lorenz"])
def test_planar_models_match_solve_ivp(case):
    if case == "pendulum":
        model, u, t_end = Pendulum(x0=(2.0, 0.5), m=1.5, L=0.8, d=0.3, input_port=True), 0.7, 5.0

        def f(t, x):
            return [x[1], (-1.5 * 9.81 * 0.8 * np.sin(x[0]) - 0.3 * x[1] + 0.7) / (1.5 * 0.64)]
    elif case == "vanderpol":
        model, u, t_end = VanDerPol(mu=2.0), None, 10.0

        def f(t, x):
            return [x[1], 2.0 * (1 - x[0] ** 2) * x[1] - x[0]]
    elif case == "lotka":
        model, u, t_end = LotkaVolterra(), None, 20.0

        def f(t, x):
            return [1.1 * x[0] - 0.4 * x[0] * x[1], 0.1 * x[0] * x[1] - 0.4 * x[1]]
    elif case == "fitzhugh":
        model, u, t_end = FitzHughNagumo(input_port=True), 0.2, 40.0

        def f(t, x):
            return [x[0] - x[0] ** 3 / 3 - x[1] + 0.7, (x[0] + 0.7 - 0.8 * x[1]) / 12.5]
    else:
        model, u, t_end = Lorenz(), None, 2.0

        def f(t, x):
            return [10 * (x[1] - x[0]), x[0] * (28 - x[2]) - x[1], x[0] * x[1] - 8 / 3 * x[2]]
    t, x, _ = simulate(model, t_end, u)
    x0 = model.continuous_state_default
    np.testing.assert_allclose(x, reference(f, x0, t), rtol=0, atol=2e-7 * max(1.0, np.abs(x).max()))


def test_pendulum_parameters_change_without_rebuilding():
    model = Pendulum(full_state_output=False)
    assert model.output_ports[0].name == "theta"
    ctx = model.create_context()
    for L in (1.0, 2.0):
        res = jx.simulate(model, ctx.with_parameter("L", L).with_continuous_state(jnp.array([1e-4, 0.0])),
                          (0.0, 1.0), options=TIGHT)
        # Small oscillations: theta = theta0 cos(sqrt(g / L) t).
        assert float(res.context.continuous_state[0]) == pytest.approx(1e-4 * np.cos(np.sqrt(9.81 / L)), rel=1e-6)


def test_bouncing_ball_bounce_times_are_analytic():
    g, e, h0 = 9.81, 0.8, 5.0
    model = BouncingBall(g=g, e=e, x0=(h0, 0.0))
    t, x, res = simulate(model, 6.0)
    t1 = np.sqrt(2 * h0 / g)
    v1 = g * t1
    hits = [t1]
    v = e * v1
    while hits[-1] + 2 * v / g < 6.0:
        hits.append(hits[-1] + 2 * v / g)
        v *= e
    assert res.stats.event_counts["BouncingBall.bounce"] == len(hits)
    # Rows at each bounce: height zero, velocity flipped from -v_k to e v_k.
    landed = np.flatnonzero(np.abs(x[:, 0]) < 1e-9)
    bounce_times = np.unique(np.round(t[landed], 9))
    np.testing.assert_allclose(bounce_times, hits, atol=1e-8)
    # Between bounces: the free-fall parabola.
    k = np.searchsorted(t, hits[0] + 0.3)
    tau = t[k] - hits[0]
    assert x[k, 0] == pytest.approx(e * v1 * tau - 0.5 * g * tau ** 2, abs=1e-8)


def test_cart_pole_matches_its_lagrangian():
    m_c, m_p, L, g, F = 1.0, 0.1, 0.5, 9.81, 0.3

    def lag(q, qd):
        # theta = 0 upright: the pole mass sits at (x + L sin(theta), L cos(theta)).
        vx = qd[0] + L * jnp.cos(q[1]) * qd[1]
        vy = -L * jnp.sin(q[1]) * qd[1]
        return 0.5 * m_c * qd[0] ** 2 + 0.5 * m_p * (vx ** 2 + vy ** 2) - m_p * g * L * jnp.cos(q[1])

    rhs = lagrangian_rhs(lag, lambda q, qd: jnp.array([F, 0.0]))
    x0 = [0.0, 0.2, 0.1, 0.0]
    t, x, _ = simulate(CartPole(x0=x0), 1.5, u=F)
    np.testing.assert_allclose(x, reference(rhs, x0, t), atol=1e-8)
    # theta = 0 is upright (unstable): a small tilt grows like cosh(lambda t), lambda^2 = (m_c + m_p) g / (m_c L).
    _, x_up, _ = simulate(CartPole(x0=[0, 1e-6, 0, 0]), 1.0, u=0.0)
    lam = np.sqrt((m_c + m_p) * g / (m_c * L))
    assert x_up[-1, 1] == pytest.approx(1e-6 * np.cosh(lam), rel=1e-6)


def test_acrobot_matches_its_lagrangian_and_conserves_energy():
    p = dict(m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=1.0, I1=0.083, I2=0.33, g=9.81)

    def positions(q):
        p1 = p["lc1"] * jnp.array([jnp.sin(q[0]), -jnp.cos(q[0])])
        p2 = p["l1"] * jnp.array([jnp.sin(q[0]), -jnp.cos(q[0])]) + p["lc2"] * jnp.array(
            [jnp.sin(q[0] + q[1]), -jnp.cos(q[0] + q[1])])
        return p1, p2

    def energy(q, qd):
        v1, v2 = jax.jvp(positions, (q,), (qd,))[1]
        T = 0.5 * p["m1"] * v1 @ v1 + 0.5 * p["I1"] * qd[0] ** 2 + 0.5 * p["m2"] * v2 @ v2 \
            + 0.5 * p["I2"] * (qd[0] + qd[1]) ** 2
        p1, p2 = positions(q)
        return T, p["g"] * (p["m1"] * p1[1] + p["m2"] * p2[1])

    def lag(q, qd):
        T, V = energy(q, qd)
        return T - V

    x0 = [1.0, -0.5, 0.0, 0.3]
    rhs = lagrangian_rhs(lag, lambda q, qd: jnp.array([0.0, 0.5]))
    t, x, _ = simulate(Acrobot(x0=x0), 2.0, u=0.5)
    np.testing.assert_allclose(x, reference(rhs, x0, t), atol=1e-8)
    _, x_free, _ = simulate(Acrobot(x0=x0), 3.0, u=0.0)
    E = [sum(energy(jnp.asarray(r[:2]), jnp.asarray(r[2:]))) for r in x_free[:: max(1, len(x_free) // 20)]]
    np.testing.assert_allclose(E, E[0], atol=1e-8)


def test_planar_quadrotor_hover_and_tilt():
    model = PlanarQuadrotor()
    m, g, I_B, r = 0.486, 9.81, 0.00383, 0.25
    # Hover thrust holds the state; a thrust difference spins it up at a constant rate.
    _, x, _ = simulate(model, 1.0, u=[m * g / 2, m * g / 2], x0=[1.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(x[-1], [1.0, 2.0, 0, 0, 0, 0], atol=1e-12)

    def f(t, x):
        u1, u2 = 2.5, 2.3
        return [x[3], x[4], x[5], -(u1 + u2) * np.sin(x[2]) / m, (u1 + u2) * np.cos(x[2]) / m - g,
                r * (u1 - u2) / I_B]

    t, x, _ = simulate(PlanarQuadrotor(), 0.5, u=[2.5, 2.3])
    np.testing.assert_allclose(x, reference(f, np.zeros(6), t), atol=1e-8)
    assert x[-1, 2] == pytest.approx(0.5 * r * 0.2 / I_B * 0.5 ** 2, rel=1e-10)


def test_arenstorf_orbit_closes_after_its_period():
    model = ArenstorfOrbit()
    x0 = np.asarray(model.continuous_state_default)
    opts = jx.SimulatorOptions(rtol=1e-12, atol=1e-13)
    res = jx.simulate(model, model.create_context(), (0.0, ArenstorfOrbit.PERIOD), options=opts)
    x_end = np.asarray(res.context.continuous_state)
    np.testing.assert_allclose(x_end, x0, atol=1e-7)  # 9e-9 measured
    # Half-way it is far from the start (the orbit does not close early).
    half = jx.simulate(model, model.create_context(), (0.0, ArenstorfOrbit.PERIOD / 2), options=opts)
    assert np.linalg.norm(np.asarray(half.context.continuous_state)[:2] - x0[:2]) > 1.0


def test_models_check_their_initial_state():
    with pytest.raises(ParameterError, match=r"Lorenz 'Lorenz': x0 must have 3 entries, got shape \(2,\)"):
        Lorenz(x0=(1.0, 2.0))
