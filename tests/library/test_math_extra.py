"""The extra math blocks against NumPy; gradients against central finite differences; jumps as events."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import math_extra as X
from jaxonomy.library.sources import Ramp, Sine

RNG = np.random.default_rng(1)
V = RNG.normal(scale=3.0, size=5)
W = RNG.normal(scale=3.0, size=5)
HALVES = np.array([-2.5, -1.5, -0.5, 0.5, 1.5, 2.5, -0.7, 0.3])
COEFFS = np.array([0.5, -1.0, 2.0, 3.0])


def evaluate(block, *inputs, params=None):
    """Output 0 of a bare block at the given inputs (its input ports are the root's external inputs)."""
    plan = get_plan(block)
    ctx = block.create_context()
    p = dict(ctx.parameters) if params is None else params
    return plan.outputs(jnp.asarray(0.0), (ctx.state,), (p,), tuple(jnp.asarray(u) for u in inputs), [(0, 0)])[0]


CASES = [
    ("Sign", X.Sign, (np.append(V, 0.0),), np.sign),
    ("Rounding_floor", lambda: X.Rounding("floor"), (HALVES,), np.floor),
    ("Rounding_ceil", lambda: X.Rounding("ceil"), (HALVES,), np.ceil),
    ("Rounding_round", lambda: X.Rounding("round"), (HALVES,), np.round),
    ("Rounding_fix", lambda: X.Rounding("fix"), (HALVES,), np.fix),
    ("Polynomial", lambda: X.Polynomial(COEFFS), (V,), lambda u: np.polyval(COEFFS, u)),
    ("Polynomial_const", lambda: X.Polynomial([4.0]), (V,), lambda u: np.polyval([4.0], u)),
    ("Atan2", X.Atan2, (V, W), np.arctan2),
    ("VectorNorm_2", X.VectorNorm, (V,), np.linalg.norm),
    ("VectorNorm_1", lambda: X.VectorNorm(1), (V,), lambda u: np.linalg.norm(u, 1)),
    ("VectorNorm_inf", lambda: X.VectorNorm("inf"), (V,), lambda u: np.linalg.norm(u, np.inf)),
    ("VectorNorm_npinf", lambda: X.VectorNorm(np.inf), (V,), lambda u: np.linalg.norm(u, np.inf)),
    ("WrapToPi", X.WrapToPi, (V * 3,), lambda u: (u + np.pi) % (2 * np.pi) - np.pi),
    ("Modulo", lambda: X.Modulo(1.5), (V,), lambda u: np.mod(u, 1.5)),
    ("Modulo_negative", lambda: X.Modulo(-1.5), (V,), lambda u: np.mod(u, -1.5)),
    ("SumOfSquares", X.SumOfSquares, (V,), lambda u: np.sum(u ** 2)),
]


@pytest.mark.parametrize("label, make, inputs, ref", CASES, ids=[c[0] for c in CASES])
def test_outputs_match_numpy(label, make, inputs, ref):
    np.testing.assert_allclose(np.asarray(evaluate(make(), *inputs)), ref(*inputs), rtol=1e-13, atol=1e-13)


def _fd_grad(f, x0, eps=1e-6):
    fd = np.zeros(np.shape(x0))
    for idx in np.ndindex(np.shape(x0)):
        e = np.zeros(np.shape(x0))
        e[idx] = eps
        fd[idx] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
    return fd


DIFFERENTIABLE = [c for c in CASES if c[1]().__block_info__.differentiable]


@pytest.mark.parametrize("label, make, inputs, ref", DIFFERENTIABLE, ids=[c[0] for c in DIFFERENTIABLE])
def test_input_gradients_match_finite_differences(label, make, inputs, ref):
    block = make()
    weights = jnp.asarray(RNG.normal(size=np.shape(ref(*inputs))))
    for k in range(len(inputs)):
        def f(x, k=k):
            args = list(inputs)
            args[k] = x
            return jnp.sum(weights * evaluate(block, *args))

        x0 = jnp.asarray(inputs[k], dtype=jnp.float64)
        np.testing.assert_allclose(np.asarray(jax.grad(f)(x0)), _fd_grad(f, x0), rtol=1e-6, atol=1e-7)


def test_wrap_to_pi_maps_pi_to_minus_pi():
    np.testing.assert_allclose(evaluate(X.WrapToPi(), jnp.array([np.pi, -np.pi, 3 * np.pi])), -np.pi, atol=1e-15)


@pytest.mark.parametrize("label, make, inputs", [
    ("Sign", X.Sign, (V,)), ("Rounding", lambda: X.Rounding("floor"), (V,)),
])
def test_piecewise_constant_blocks_have_zero_gradient(label, make, inputs):
    assert not make().__block_info__.differentiable
    g = jax.grad(lambda u: jnp.sum(evaluate(make(), u)))(jnp.asarray(inputs[0]))
    np.testing.assert_array_equal(g, 0.0)


@pytest.mark.parametrize("make, name", [(lambda: X.Polynomial(COEFFS), "coefficients"),
                                        (lambda: X.Modulo(np.array([1.5, 2.0, 2.5, 3.0, 3.5])), "divisor")])
def test_parameter_gradients_match_finite_differences(make, name):
    block = make()
    p0 = dict(block.create_context().parameters)

    def f(x):
        return jnp.sum(evaluate(block, V, params={**p0, name: x}) * jnp.arange(1.0, 6.0))

    x0 = p0[name]
    np.testing.assert_allclose(np.asarray(jax.grad(f)(x0)), _fd_grad(f, x0), rtol=1e-6, atol=1e-8)


def test_jumps_are_located_as_events():
    """Sign of a sine, floor / modulo / wrap of a ramp: the solver stops at every jump."""
    b = jx.DiagramBuilder()
    sine = b.add(Sine(frequency=2 * np.pi, phase=0.3, name="sine"))  # zeros at t = (k pi - 0.3) / (2 pi)
    ramp = b.add(Ramp(slope=2.0, start_time=0.0, name="ramp"))  # u = 2 t
    sign, floor = b.add(X.Sign(name="sign")), b.add(X.Rounding("floor", name="floor"))
    mod, wrap = b.add(X.Modulo(0.75, name="mod")), b.add(X.WrapToPi(name="wrap"))
    b.connect(sine.output_ports[0], sign.input_ports[0])
    for blk in (floor, mod, wrap):
        b.connect(ramp.output_ports[0], blk.input_ports[0])
    diagram = b.build()
    rec = {k: blk.output_ports[0] for k, blk in dict(sign=sign, floor=floor, mod=mod, wrap=wrap).items()}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.9), recorded_signals=rec,
                      options=jx.SimulatorOptions(max_minor_step_size=0.1))
    counts = res.stats.event_counts
    # Sine zeros in (0, 3.9): 2 pi t + 0.3 = k pi for k = 1 .. 7; u = 2 t < 7.8 crosses the integers
    # 1 .. 7, the multiples 0.75 .. 7.5 of 0.75 (10 of them) and one wrap point pi + 2 k pi (pi).
    assert counts["sign.sign"] == 7
    assert counts["floor.level"] == 7
    assert counts["mod.wrap"] == 10
    assert counts["wrap.wrap"] == 1
    t = np.asarray(res.time)
    u = 2 * t
    np.testing.assert_allclose(res.outputs["wrap"], (u + np.pi) % (2 * np.pi) - np.pi, atol=1e-9)
    # Every jump is a recorded pair of rows at the crossing time.
    k = np.flatnonzero(np.diff(np.asarray(res.outputs["floor"])) != 0)
    np.testing.assert_allclose(t[k + 1], np.arange(1, 8) / 2.0, atol=1e-9)


@pytest.mark.parametrize("make, needle", [
    (lambda: X.Rounding("trunc", name="r"), "Rounding 'r': function='trunc' is not one of ['floor', 'ceil', 'round', 'fix']"),
    (lambda: X.Polynomial([], name="p"), "Polynomial 'p': coefficients=[] must be a non-empty 1-D array"),
    (lambda: X.Polynomial([[1.0, 2.0]], name="p"), "Polynomial 'p': coefficients=[[1.0, 2.0]] must be"),
    (lambda: X.VectorNorm(3, name="n"), "VectorNorm 'n': ord=3 is not one of [1, 2, 'inf']"),
    (lambda: X.Modulo(0.0, name="m"), "Modulo 'm': divisor=0.0 must be non-zero"),
])
def test_validation_messages_name_block_parameter_value_and_allowed(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("math")
    assert set(X.__all__) <= set(blocks)
    for name in X.__all__:
        info = blocks[name]
        block = info.cls(**info.example_args)
        assert len(block.output_ports) == 1 and len(block.input_ports) == len(info.inputs)
        eval(info.example, vars(X))
