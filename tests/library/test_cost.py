"""Quadratic cost blocks against NumPy and a closed-form integral; gradients against finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import Constant, IntegratedQuadraticCost, QuadraticCost, Sine

RNG = np.random.default_rng(2)
M = RNG.normal(size=(3, 3))
Q = M @ M.T + np.eye(3)
R = np.array([[0.7, 0.1], [0.1, 0.4]])
X0, U0 = RNG.normal(size=3), RNG.normal(size=2)


def evaluate(block, x, u, params=None):
    plan = get_plan(block)
    ctx = block.create_context()
    p = dict(ctx.parameters) if params is None else params
    return plan.outputs(jnp.asarray(0.0), (ctx.state,), (p,), (jnp.asarray(x), jnp.asarray(u)), [(0, 0)])[0]


def test_running_cost_matches_numpy_and_scalar_weights():
    assert float(evaluate(QuadraticCost(Q, R), X0, U0)) == pytest.approx(X0 @ Q @ X0 + U0 @ R @ U0, rel=1e-14)
    assert float(evaluate(QuadraticCost(2.0, 0.5), X0, U0)) == pytest.approx(2 * X0 @ X0 + 0.5 * U0 @ U0, rel=1e-14)
    assert float(evaluate(QuadraticCost([[3.0]], [[1.0]]), 2.0, -1.0)) == pytest.approx(13.0)


def test_gradients_match_finite_differences():
    block = QuadraticCost(Q, R)
    p0 = dict(block.create_context().parameters)
    gx, gu = jax.grad(lambda x, u: evaluate(block, x, u), argnums=(0, 1))(jnp.asarray(X0), jnp.asarray(U0))
    np.testing.assert_allclose(gx, 2 * Q @ X0, rtol=1e-12)
    np.testing.assert_allclose(gu, 2 * R @ U0, rtol=1e-12)
    gQ = jax.grad(lambda q: evaluate(block, X0, U0, params={**p0, "Q": q}))(p0["Q"])
    eps, i, j = 1e-6, 0, 2
    e = np.zeros((3, 3))
    e[i, j] = eps
    fd = (evaluate(block, X0, U0, {**p0, "Q": p0["Q"] + e}) - evaluate(block, X0, U0, {**p0, "Q": p0["Q"] - e})) / (2 * eps)
    assert float(gQ[i, j]) == pytest.approx(float(fd), rel=1e-7)
    np.testing.assert_allclose(gQ, np.outer(X0, X0), rtol=1e-12)


def test_integrated_cost_matches_the_closed_form_and_the_running_cost():
    """x = [sin t, 0], u = 2: J(T) = q11 (T/2 - sin 2T / 4) + 4 r T."""
    b = jx.DiagramBuilder()
    sine = b.add(Sine(name="sine"))
    mux = b.add(jx.library.Multiplexer(2, name="mux"))
    zero, two = b.add(Constant(0.0, name="zero")), b.add(Constant([2.0], name="two"))
    q = np.array([[1.5, 0.2], [0.2, 1.0]])
    run = b.add(QuadraticCost(q, [[0.3]], name="run"))
    acc = b.add(IntegratedQuadraticCost(q, [[0.3]], initial_state=1.0, name="acc"))
    b.connect(sine.output_ports[0], mux.input_ports[0])
    b.connect(zero.output_ports[0], mux.input_ports[1])
    for blk in (run, acc):
        b.connect(mux.output_ports[0], blk.input_ports[0])
        b.connect(two.output_ports[0], blk.input_ports[1])
    diagram = b.build()
    T = 2.0
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T), recorded_signals={"run": run.output_ports[0]},
                      options=jx.SimulatorOptions(rtol=1e-11, atol=1e-12))
    t = np.asarray(res.time)
    np.testing.assert_allclose(res.outputs["run"], 1.5 * np.sin(t) ** 2 + 0.3 * 4, atol=1e-12)
    J = float(res.context[acc.system_id].continuous_state)
    assert J == pytest.approx(1.0 + 1.5 * (T / 2 - np.sin(2 * T) / 4) + 0.3 * 4 * T, rel=1e-9)


@pytest.mark.parametrize("make, needle", [
    (lambda: QuadraticCost(np.ones((2, 3)), 1.0, name="c"), "QuadraticCost 'c': Q has shape (2, 3); give a square"),
    (lambda: IntegratedQuadraticCost(1.0, [1.0, 2.0], name="c"), "IntegratedQuadraticCost 'c': R has shape (2,)"),
])
def test_weights_must_be_square(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)
