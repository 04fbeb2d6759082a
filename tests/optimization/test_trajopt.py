"""Trajectory optimisation: the three transcriptions agree, constraints hold,
and a linear-quadratic problem matches the discrete Riccati solution."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxonomy.framework.errors import ParameterError
from jaxonomy.optimization.trajopt import trajopt


def pendulum(x, u):
    return jnp.array([x[1], -9.81 * jnp.sin(x[0]) - 0.1 * x[1] + u[0]])


SWING = dict(N=40, dt=0.1, Q=[1.0, 0.1], QN=[100.0, 10.0], R=[0.01], x_ref=[np.pi, 0.0], lb_u=-4.0, ub_u=4.0,
             u_init=[0.5], max_iter=100)


@pytest.fixture(scope="module")
def swing_ups():
    return {m: trajopt(pendulum, [0.0, 0.0], method=m, nh=2, **SWING)
            for m in ("shooting", "transcription", "hermite_simpson")}


def test_swing_up_reaches_the_top_within_the_bounds(swing_ups):
    for method, res in swing_ups.items():
        assert bool(res.converged), method
        assert float(res.violation) < 1e-8
        assert np.abs(res.u).max() <= 4.0 + 1e-9
        assert abs(res.x[-1, 0] - np.pi) < 0.05 and abs(res.x[-1, 1]) < 0.1, (method, res.x[-1])


def test_shooting_and_transcription_find_the_same_optimum(swing_ups):
    s, t = swing_ups["shooting"], swing_ups["transcription"]
    # Same discretisation (RK4, 2 steps per interval): the same problem in different variables.
    assert float(s.cost) == pytest.approx(float(t.cost), rel=1e-7)
    np.testing.assert_allclose(s.u, t.u, atol=1e-5)
    np.testing.assert_allclose(s.x, t.x, atol=1e-6)
    # Collocation is a different discretisation of the same continuous problem: close, not equal.
    assert float(swing_ups["hermite_simpson"].cost) == pytest.approx(float(t.cost), rel=0.05)


def test_linear_quadratic_problem_matches_the_riccati_recursion():
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    B = np.array([[0.0], [1.0]])
    dt, N = 0.1, 25
    Q, R, QN = np.diag([2.0, 0.5]), np.array([[0.3]]), np.diag([5.0, 1.0])
    # One RK4 step per interval of a linear system is the map x -> Ad x + Bd u with Taylor-polynomial matrices.
    Ad = np.eye(2) + dt * A + (dt * A) @ (dt * A) / 2 + np.linalg.matrix_power(dt * A, 3) / 6 + \
        np.linalg.matrix_power(dt * A, 4) / 24
    Bd = dt * (np.eye(2) + dt * A / 2 + (dt * A) @ (dt * A) / 6 + np.linalg.matrix_power(dt * A, 3) / 24) @ B
    x0 = np.array([1.0, 0.0])
    res = trajopt(lambda x, u: jnp.asarray(A) @ x + jnp.asarray(B) @ u, x0, N=N, dt=dt, Q=Q, R=R, QN=QN,
                  method="transcription")
    # Backward Riccati recursion for sum x'Qx + u'Ru + x_N' QN x_N.
    P, gains = QN, []
    for _ in range(N):
        K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        P = Q + Ad.T @ P @ (Ad - Bd @ K)
        gains.append(K)
    x, us = x0, []
    for K in reversed(gains):
        u = -K @ x
        us.append(u)
        x = Ad @ x + Bd @ u
    np.testing.assert_allclose(res.u, np.array(us), atol=1e-8)
    assert float(res.cost) == pytest.approx(float(x0 @ P @ x0), rel=1e-8)


def test_errors():
    with pytest.raises(ParameterError, match="method='collocation' is not one of"):
        trajopt(pendulum, [0.0, 0.0], N=5, dt=0.1, Q=1.0, R=1.0, method="collocation")
    with pytest.raises(ParameterError, match="cannot bound the states"):
        trajopt(pendulum, [0.0, 0.0], N=5, dt=0.1, Q=1.0, R=1.0, method="shooting", lb_x=[-1.0, -1.0])
    with pytest.raises(ParameterError, match=r"x_ref has shape \(3,\)"):
        trajopt(pendulum, [0.0, 0.0], N=5, dt=0.1, Q=1.0, R=1.0, x_ref=[1.0, 2.0, 3.0])


@pytest.mark.parametrize("module", ["qp", "plant", "trajopt"])
def test_module_docstring_examples_run(module):
    import importlib
    import re

    doc = importlib.import_module(f"jaxonomy.optimization.{module}").__doc__
    blocks = re.findall(r"```python\n(.*?)```", doc, re.S)
    assert blocks
    for code in blocks:
        exec(code, {})


def test_sqp_recovers_from_an_infeasible_linearisation():
    from jaxonomy.optimization import solve_least_squares_nlp

    # At the start the linearised circle constraint needs a step of ~500, far outside the bounds:
    # the first QP is infeasible and the elastic QP takes over.
    sol = solve_least_squares_nlp(lambda z: jnp.array([z[0] - 2.0, z[1]]), jnp.array([1e-3, 0.0]),
                                  lambda z: jnp.array([z[0] ** 2 + z[1] ** 2 - 1.0]), lb=jnp.array([0.0, -2.0]),
                                  ub=jnp.array([1.1, 2.0]), max_iter=50)
    assert bool(sol.converged)
    np.testing.assert_allclose(sol.z, [1.0, 0.0], atol=1e-7)
