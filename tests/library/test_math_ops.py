"""Math blocks against NumPy; gradients against central finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import math_ops as M
from jaxonomy.library.sources import Sine

RNG = np.random.default_rng(0)
V3 = RNG.normal(size=3)
W3 = RNG.normal(size=3)
POS = RNG.uniform(0.5, 2.0, size=3)
A = RNG.normal(size=(3, 3)) + 3 * np.eye(3)
B = RNG.normal(size=(3, 2))
C = RNG.normal(size=(2, 4))


def evaluate(block, *inputs, params=None):
    """Output 0 of a bare block at the given inputs (its input ports are the root's external inputs)."""
    plan = get_plan(block)
    ctx = block.create_context()
    p = dict(ctx.parameters) if params is None else params
    return plan.outputs(jnp.asarray(0.0), (ctx.state,), (p,), tuple(jnp.asarray(u) for u in inputs), [(0, 0)])[0]


# (block, inputs, NumPy reference)
CASES = [
    ("Gain", lambda: M.Gain(np.array([1.0, -2.0, 0.5])), (V3,), lambda u: np.array([1.0, -2.0, 0.5]) * u),
    ("Offset", lambda: M.Offset(1.5), (V3,), lambda u: u + 1.5),
    ("Abs", M.Abs, (V3,), np.abs),
    ("Reciprocal", M.Reciprocal, (POS,), lambda u: 1 / u),
    ("SquareRoot", M.SquareRoot, (POS,), np.sqrt),
    ("Power", lambda: M.Power(2.5), (POS,), lambda u: u**2.5),
    ("Exponent_exp", lambda: M.Exponent("exp"), (V3,), np.exp),
    ("Exponent_2", lambda: M.Exponent("2"), (V3,), np.exp2),
    ("Exponent_10", lambda: M.Exponent("10"), (V3,), lambda u: 10.0**u),
    ("Exponent_num", lambda: M.Exponent(3.0), (V3,), lambda u: 3.0**u),
    ("Logarithm", M.Logarithm, (POS,), np.log),
    ("Logarithm_2", lambda: M.Logarithm("2"), (POS,), np.log2),
    ("Logarithm_10", lambda: M.Logarithm("10"), (POS,), np.log10),
    ("Logarithm_num", lambda: M.Logarithm(5.0), (POS,), lambda u: np.log(u) / np.log(5.0)),
    ("SumOfElements", M.SumOfElements, (A,), np.sum),
    ("ProductOfElements", M.ProductOfElements, (V3,), np.prod),
    ("MatrixInversion", M.MatrixInversion, (A,), np.linalg.inv),
    ("MatrixTransposition", M.MatrixTransposition, (B,), np.transpose),
    ("ScalarBroadcast", lambda: M.ScalarBroadcast(2, 3), (1.7,), lambda u: np.full((2, 3), u)),
    ("ScalarBroadcast_vec", lambda: M.ScalarBroadcast(4, None), (1.7,), lambda u: np.full(4, u)),
    ("Adder", lambda: M.Adder(3, operators="+-+"), (V3, W3, POS), lambda a, b, c: a - b + c),
    ("Adder_list", lambda: M.Adder(2, operators=["-", "-"]), (V3, W3), lambda a, b: -a - b),
    ("Arithmetic", lambda: M.Arithmetic(3, operators="+*-"), (V3, W3, POS), lambda a, b, c: a * b - c),
    ("Arithmetic_div", lambda: M.Arithmetic(3, operators="/+*"), (POS, W3, V3), lambda a, b, c: (1 / a + b) * c),
    ("Product", lambda: M.Product(3, operators="**/"), (V3, W3, POS), lambda a, b, c: a * b / c),
    ("Product_lead_div", lambda: M.Product(2, operators="/*"), (POS, W3), lambda a, b: b / a),
    ("MinMax_max", lambda: M.MinMax(2, "max"), (V3, W3), np.maximum),
    ("MinMax_min3", lambda: M.MinMax(3, "min"), (V3, W3, POS), lambda a, b, c: np.minimum(np.minimum(a, b), c)),
    ("MinMax_reduce", lambda: M.MinMax(1, "max"), (V3,), np.max),
    ("CrossProduct", M.CrossProduct, (V3, W3), np.cross),
    ("DotProduct", M.DotProduct, (V3, W3), np.dot),
    ("MatrixMultiplication", lambda: M.MatrixMultiplication(3), (A, B, C), lambda a, b, c: a @ b @ c),
    ("MatrixConcatenation", lambda: M.MatrixConcatenation(2, axis=1), (A, B), lambda a, b: np.concatenate([a, b], 1)),
    ("Stack", lambda: M.Stack(2, axis=1), (V3, W3), lambda a, b: np.stack([a, b], 1)),
]
CASES += [(f"Trigonometric_{f}", (lambda f=f: M.Trigonometric(f)), (x,), ref) for f, x, ref in [
    ("sin", V3, np.sin), ("cos", V3, np.cos), ("tan", V3 / 3, np.tan), ("asin", V3 / 4, np.arcsin),
    ("acos", V3 / 4, np.arccos), ("atan", V3, np.arctan), ("sinh", V3, np.sinh), ("cosh", V3, np.cosh),
    ("tanh", V3, np.tanh), ("asinh", V3, np.arcsinh), ("acosh", 1 + POS, np.arccosh), ("atanh", V3 / 4, np.arctanh),
]]


@pytest.mark.parametrize("label, make, inputs, ref", CASES, ids=[c[0] for c in CASES])
def test_outputs_match_numpy(label, make, inputs, ref):
    got = np.asarray(evaluate(make(), *inputs))
    np.testing.assert_allclose(got, ref(*inputs), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("label, make, inputs, ref", CASES, ids=[c[0] for c in CASES])
def test_input_gradients_match_finite_differences(label, make, inputs, ref):
    block = make()
    assert block.__block_info__.differentiable
    shape = np.shape(ref(*inputs))
    weights = jnp.asarray(RNG.normal(size=shape))
    for k in range(len(inputs)):
        def f(x, k=k):
            args = list(inputs)
            args[k] = x
            return jnp.sum(weights * evaluate(block, *args))

        x0 = jnp.asarray(inputs[k], dtype=jnp.float64)
        grad = np.asarray(jax.grad(f)(x0))
        fd = np.zeros(np.shape(x0))
        eps = 1e-6
        for idx in np.ndindex(np.shape(x0)):
            e = np.zeros(np.shape(x0))
            e[idx] = eps
            fd[idx] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7, err_msg=f"input {k}")


@pytest.mark.parametrize("make, name, inputs", [
    (lambda: M.Gain(np.array([1.0, -2.0, 0.5])), "gain", (V3,)),
    (lambda: M.Offset(np.array([0.1, 0.2, 0.3])), "offset", (V3,)),
    (lambda: M.Power(1.5), "exponent", (POS,)),
    (lambda: M.Exponent(2.5), "base", (V3,)),
    (lambda: M.Logarithm(3.0), "base", (POS,)),
    (lambda: M.Product(2, operators="*/", denominator_limit=0.3), "denominator_limit",
     (V3, np.array([0.1, -0.2, 2.0]))),
])
def test_parameter_gradients_match_finite_differences(make, name, inputs):
    block = make()
    ctx = block.create_context()
    p0 = dict(ctx.parameters)

    def f(x):
        return jnp.sum(evaluate(block, *inputs, params={**p0, name: x}) * jnp.arange(1.0, 4.0))

    x0 = p0[name]
    g = np.asarray(jax.grad(f)(x0))
    eps = 1e-6
    fd = np.zeros(np.shape(x0))
    for idx in np.ndindex(np.shape(x0)):
        e = np.zeros(np.shape(x0))
        e[idx] = eps
        fd[idx] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def test_product_division_by_zero_behaviours_and_finite_gradients():
    num, den = jnp.array([1.0, -2.0, 0.0, 3.0]), jnp.array([0.0, 0.0, 0.0, 2.0])
    ieee = evaluate(M.Product(2, operators="*/"), num, den)
    np.testing.assert_array_equal(ieee[:2], [np.inf, -np.inf])
    assert np.isnan(ieee[2]) and ieee[3] == 1.5
    np.testing.assert_array_equal(evaluate(M.Product(2, "*/", divide_by_zero_behavior="zero"), num, den),
                                  [0.0, 0.0, 0.0, 1.5])
    nan = np.asarray(evaluate(M.Product(2, "*/", divide_by_zero_behavior="nan"), num, den))
    assert np.all(np.isnan(nan[:3])) and nan[3] == 1.5
    limited = evaluate(M.Product(2, "*/", denominator_limit=0.5), num, jnp.array([0.0, -0.1, 0.2, 2.0]))
    np.testing.assert_allclose(limited, [2.0, 4.0, 0.0, 1.5])
    g = jax.grad(lambda d: jnp.sum(evaluate(M.Product(2, "*/", divide_by_zero_behavior="zero"), num, d)))(den)
    assert np.all(np.isfinite(g)) and abs(g[3] - (-3.0 / 4.0)) < 1e-15


def test_blocks_inside_a_simulation():
    """Math blocks evaluated by the simulator along a sine, with a new gain value reusing the program."""
    b = jx.DiagramBuilder()
    sine = b.add(Sine(amplitude=2.0, frequency=1.5, name="sine"))
    gain = b.add(M.Gain(3.0, name="gain"))
    add = b.add(M.Adder(2, operators="+-", name="add"))
    prod = b.add(M.Product(2, operators="*/", name="prod"))
    off = b.add(M.Offset(5.0, name="off"))
    b.connect(sine.output_ports[0], gain.input_ports[0])
    b.connect(gain.output_ports[0], add.input_ports[0])
    b.connect(sine.output_ports[0], add.input_ports[1])
    b.connect(sine.output_ports[0], off.input_ports[0])
    b.connect(add.output_ports[0], prod.input_ports[0])
    b.connect(off.output_ports[0], prod.input_ports[1])
    diagram = b.build()
    rec = {"prod": prod.output_ports[0]}
    ctx = diagram.create_context()
    res = jx.simulate(diagram, ctx, (0.0, 2.0), recorded_signals=rec,
                      options=jx.SimulatorOptions(max_minor_step_size=0.1))
    s = 2.0 * np.sin(1.5 * res.time)
    np.testing.assert_allclose(res.outputs["prod"], (3 * s - s) / (s + 5), atol=1e-13)
    ctx[gain.system_id].parameters["gain"] = -1.0
    programs = set(diagram._plan_cache)
    res = jx.simulate(diagram, ctx, (0.0, 2.0), recorded_signals=rec,
                      options=jx.SimulatorOptions(max_minor_step_size=0.1))
    assert set(diagram._plan_cache) == programs
    s = 2.0 * np.sin(1.5 * res.time)
    np.testing.assert_allclose(res.outputs["prod"], (-s - s) / (s + 5), atol=1e-13)


@pytest.mark.parametrize("make, needle", [
    (lambda: M.Adder(0, name="a"), "Adder 'a': n_in=0"),
    (lambda: M.Adder(2.5, name="a"), "Adder 'a': n_in=2.5"),
    (lambda: M.Adder(2, operators="+*", name="a"), "Adder 'a': operators='+*'"),
    (lambda: M.Adder(3, operators="+-", name="a"), "Adder 'a': operators='+-' has 2 operator(s) but n_in=3"),
    (lambda: M.Adder(2, dtype="float99", name="a"), "Adder 'a': dtype='float99'"),
    (lambda: M.Arithmetic(2, operators="+^", name="r"), "Arithmetic 'r': operators='+^'"),
    (lambda: M.Product(2, operators="*+", name="p"), "Product 'p': operators='*+'"),
    (lambda: M.Product(2, denominator_limit=0.0, name="p"), "Product 'p': denominator_limit=0.0"),
    (lambda: M.Product(2, divide_by_zero_behavior="skip", name="p"), "Product 'p': divide_by_zero_behavior='skip'"),
    (lambda: M.MinMax(2, "median", name="m"), "MinMax 'm': operator='median'"),
    (lambda: M.Exponent("3", name="e"), "Exponent 'e': base='3'"),
    (lambda: M.Exponent(-2.0, name="e"), "Exponent 'e': base=-2.0"),
    (lambda: M.Logarithm("ln", name="l"), "Logarithm 'l': base='ln'"),
    (lambda: M.Logarithm(1.0, name="l"), "Logarithm 'l': base=1.0"),
    (lambda: M.Trigonometric("sec", name="t"), "Trigonometric 't': function='sec'"),
    (lambda: M.ScalarBroadcast(-1, 2, name="s"), "ScalarBroadcast 's': m=-1"),
    (lambda: M.ScalarBroadcast(2, -1, name="s"), "ScalarBroadcast 's': n=-1"),
    (lambda: M.MatrixMultiplication(1, name="mm"), "MatrixMultiplication 'mm': n_in=1"),
    (lambda: M.MatrixConcatenation(2, axis=0.5, name="mc"), "MatrixConcatenation 'mc': axis=0.5"),
    (lambda: M.Stack(0, name="st"), "Stack 'st': n_in=0"),
])
def test_validation_messages_name_block_and_parameter(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("math")
    assert set(M.__all__) <= set(blocks)
    for name in M.__all__:
        info = blocks[name]
        block = info.cls(**info.example_args)
        assert len(block.output_ports) == 1
        if not any("{i}" in p.name for p in info.inputs):
            assert len(block.input_ports) == len(info.inputs)
        eval(info.example, vars(M))
