"""The native QP solver against OSQP, closed forms and finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp

from jaxonomy.optimization import solve_qp

osqp = pytest.importorskip("osqp")


def random_qp(seed, n=12, m=15, p=2):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    q = rng.normal(size=n)
    G = rng.normal(size=(m, n))
    h = rng.uniform(0.1, 1.0, size=m)
    A = rng.normal(size=(p, n))
    b = A @ (0.01 * rng.normal(size=n))
    lb, ub = -0.4 * np.ones(n), 0.4 * np.ones(n)
    return P, q, G, h, A, b, lb, ub


def osqp_solution(P, q, G, h, A, b, lb, ub):
    n = q.size
    prob = osqp.OSQP()
    C = sp.csc_matrix(np.vstack([G, A, np.eye(n)]))
    lo = np.concatenate([np.full(G.shape[0], -np.inf), b, lb])
    hi = np.concatenate([h, b, ub])
    prob.setup(sp.csc_matrix(np.triu(P)), q, C, lo, hi, eps_abs=1e-10, eps_rel=1e-10, polishing=True,
               verbose=False, max_iter=200000)
    res = prob.solve(raise_error=False)
    assert res.info.status == "solved"
    return res.x


@pytest.mark.parametrize("seed", range(4))
def test_matches_osqp_on_random_problems(seed):
    problem = random_qp(seed)
    sol = jax.jit(solve_qp)(*problem)
    assert bool(sol.converged) and int(sol.iterations) < 30
    ref = osqp_solution(*problem)
    np.testing.assert_allclose(sol.x, ref, atol=1e-7)
    P, q, G, h, A, b, lb, ub = problem
    # KKT at the solution: stationarity, feasibility, complementarity, dual sign.
    x, z, y = np.asarray(sol.x), np.asarray(sol.z), np.asarray(sol.y)
    Gall = np.vstack([G, -np.eye(q.size), np.eye(q.size)])
    hall = np.concatenate([h, -lb, ub])
    np.testing.assert_allclose(P @ x + q + Gall.T @ z + A.T @ y, 0.0, atol=1e-8)
    assert np.all(Gall @ x <= hall + 1e-9) and np.all(z >= 0)
    np.testing.assert_allclose(z * (hall - Gall @ x), 0.0, atol=1e-9)


def test_box_qp_has_the_clipped_closed_form():
    d = jnp.array([1.0, 2.0, 4.0, 0.5])
    q = jnp.array([-3.0, 1.0, -0.4, 0.2])
    lb = jnp.array([-1.0, -np.inf, 0.0, -0.1])
    ub = jnp.array([1.0, 0.1, np.inf, np.inf])
    sol = solve_qp(jnp.diag(d), q, lb=lb, ub=ub)
    np.testing.assert_allclose(sol.x, jnp.clip(-q / d, lb, ub), atol=1e-9)
    # Infinite bounds are masked: their multipliers are zero.
    assert float(sol.z[1]) == pytest.approx(0.0, abs=1e-12)


def test_equality_only_and_unconstrained():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(5, 5))
    P = M @ M.T + np.eye(5)
    q = rng.normal(size=5)
    A = rng.normal(size=(2, 5))
    b = rng.normal(size=2)
    sol = solve_qp(P, q, A=A, b=b)
    K = np.block([[P, A.T], [A, np.zeros((2, 2))]])
    ref = np.linalg.solve(K, np.concatenate([-q, b]))
    np.testing.assert_allclose(sol.x, ref[:5], atol=1e-9)
    np.testing.assert_allclose(sol.y, ref[5:], atol=1e-8)
    np.testing.assert_allclose(solve_qp(P, q).x, np.linalg.solve(P, -q), atol=1e-10)


def test_vmap_matches_a_loop_and_warm_start_does_not_change_the_answer():
    P, q, G, h, A, b, lb, ub = random_qp(7)
    qs = jnp.stack([q, 0.5 * q, -q])
    batched = jax.vmap(lambda qq: solve_qp(P, qq, G, h, A, b, lb, ub).x)(qs)
    for k in range(3):
        np.testing.assert_allclose(batched[k], solve_qp(P, qs[k], G, h, A, b, lb, ub).x, atol=1e-10)
    cold = solve_qp(P, q, G, h, A, b, lb, ub)
    warm = solve_qp(P, q, G, h, A, b, lb, ub, x0=cold.x + 0.01)
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-8)


def test_implicit_gradients_match_finite_differences():
    P, q, G, h, A, b, lb, ub = random_qp(11, n=6, m=5, p=2)
    c = np.random.default_rng(0).normal(size=6)

    def loss(P, q, G, h, A, b, lb):
        x = solve_qp(P, q, G, h, A, b, lb, ub).x
        return c @ x + 0.3 * jnp.sum(x**2)

    args = [jnp.asarray(a) for a in (P, q, G, h, A, b, lb)]
    grads = jax.jit(jax.grad(loss, argnums=tuple(range(7))))(*args)
    loss = jax.jit(loss)
    sol = solve_qp(*args, ub)
    assert np.sum(np.asarray(sol.z) > 1e-6) >= 2  # some constraints are active
    for i, g in enumerate(grads):
        a = np.asarray(args[i])
        fd = np.zeros_like(a)
        for idx in np.ndindex(a.shape):
            e = np.zeros_like(a)
            e[idx] = 1e-6
            plus, minus = list(args), list(args)
            plus[i], minus[i] = a + e, a - e
            fd[idx] = (loss(*plus) - loss(*minus)) / 2e-6
        np.testing.assert_allclose(g, fd, atol=1e-6 * (1 + np.abs(fd).max()))
    # Forward mode agrees with reverse mode.
    jvp = jax.jvp(lambda qq: loss(args[0], qq, *args[2:]), (args[1],), (jnp.ones(6),))[1]
    assert float(jvp) == pytest.approx(float(jnp.sum(grads[1])), rel=1e-8)


def test_infeasible_problem_reports_not_converged():
    sol = solve_qp(jnp.eye(2), jnp.zeros(2), G=jnp.array([[1.0, 0.0], [-1.0, 0.0]]), h=jnp.array([-1.0, -1.0]))
    assert not bool(sol.converged)


def test_argument_errors():
    with pytest.raises(ValueError, match="G was given without h"):
        solve_qp(jnp.eye(2), jnp.zeros(2), G=jnp.eye(2))
    with pytest.raises(ValueError, match="A was given without b"):
        solve_qp(jnp.eye(2), jnp.zeros(2), A=jnp.eye(2))
