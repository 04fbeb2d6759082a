"""ExpressionODE and Expression: the whitelist parser and the blocks built on it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx
from jaxonomy.library import Constant
from jaxonomy.library.expression import Expression, ExpressionError, ExpressionODE, parse_expression


def test_parser_computes_the_usual_math():
    f = parse_expression("a*sin(u) + (1 if u > 0 else -1) + max(u, 2, 3) + x[1] - 2**3 % 5 + pi - e",
                         {"a", "u", "x"})
    got = f({"a": 2.0, "u": 0.5, "x": jnp.array([1.0, 2.0])})
    want = 2 * np.sin(0.5) + 1 + 3 + 2.0 - (2**3 % 5) + np.pi - np.e
    assert float(got) == pytest.approx(want, rel=1e-12)
    g = parse_expression("0 < u <= 1 and not u == 0.5 or abs(u) > 10", {"u"})
    assert bool(g({"u": 0.7})) and not bool(g({"u": 0.5})) and bool(g({"u": -20.0}))


@pytest.mark.parametrize("text, message", [
    ("__import__('os')", "the function '__import__' is not allowed"),
    ("u.real", "attribute access ('.real') is not allowed"),
    ("().__class__", "attribute access ('.__class__') is not allowed"),
    ("10**10**10", "the exponent 1e+10 is too large"),
    ("9**9**9", "is too large"),
    ("u**5000", "the exponent 5000 is too large"),
    ("os", "unknown name 'os'"),
    ("lambda: 1", "lambdas and function definitions are not allowed"),
    ("[u for u in x]", "comprehensions are not allowed"),
    ("'text'", "is not a number"),
    ("exec('1')", "the function 'exec' is not allowed"),
    ("sinn(u)", "did you mean sin"),
    ("exp(u, 2)", "exp() takes 1 argument(s), got 2"),
    ("x[u]", "an index must be a literal integer"),
    ("(x := 1)", "assignments are not allowed"),
    ("u if", "does not parse"),
    ("(" * 300 + "u" + ")" * 300, "too many nested parentheses"),
    ("-" * 1500 + "u", "has more than 400 parts"),
    ("u+" * 1200 + "u", "characters long"),
    ("1e400", "is too large"),
    ("", "the expression is empty"),
])
def test_parser_rejects_everything_outside_the_whitelist(text, message):
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, {"u", "x"})
    assert message in str(info.value)


def test_expression_ode_matches_scipy_on_van_der_pol():
    mu = 1.5
    ode = ExpressionODE(states=["x", "v"], equations=["v", "mu*(1 - x**2)*v - x"], parameters={"mu": mu},
                        initial_state=[2.0, 0.0])
    res = jx.simulate(ode, ode.create_context(), (0.0, 5.0), jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    ref = solve_ivp(lambda t, y: [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]], (0, 5), [2.0, 0.0],
                    rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(res.context.continuous_state), ref.y[:, -1], atol=1e-7)


def test_expression_ode_with_input_and_gradient_against_finite_differences():
    builder = jx.DiagramBuilder()
    src = builder.add(Constant(1.0, name="u"))
    ode = builder.add(ExpressionODE(states=["x", "v"], equations=["v", "-k*x - c*v + u"],
                                    parameters={"k": 2.0, "c": 0.5}, inputs=["u"], initial_state=[1.0, 0.0],
                                    name="plant"))
    builder.connect(src.output_ports[0], ode.input_ports[0])
    assert ode.input_ports[0].name == "u"
    diagram = builder.build()
    ctx = diagram.create_context()

    def final_x(k):
        c = ctx.with_parameter("plant.k", k)
        res = jx.simulate(diagram, c, (0.0, 2.0), jx.SimulatorOptions(enable_autodiff=True, rtol=1e-10, atol=1e-12))
        return res.context[ode.system_id].continuous_state[0]

    k0 = 2.0
    ref = solve_ivp(lambda t, y: [y[1], -k0 * y[0] - 0.5 * y[1] + 1.0], (0, 2), [1.0, 0.0], rtol=1e-12, atol=1e-12)
    assert float(final_x(k0)) == pytest.approx(ref.y[0, -1], abs=1e-7)
    grad = float(jax.grad(final_x)(k0))
    h = 1e-4
    fd = (float(final_x(k0 + h)) - float(final_x(k0 - h))) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-4)


def test_expression_block_feeds_through():
    builder = jx.DiagramBuilder()
    src = builder.add(Constant(0.5, name="src"))
    expr = builder.add(Expression(expression="a*sin(u) + t", inputs=["u"], parameters={"a": 3.0}, name="f"))
    builder.connect(src.output_ports[0], expr.input_ports[0])
    diagram = builder.build()
    ctx = diagram.create_context(time=0.25)
    assert float(expr.output_ports[0].eval(ctx)) == pytest.approx(3 * np.sin(0.5) + 0.25)
    assert float(expr.output_ports[0].eval(ctx.with_parameter("f.a", 1.0))) == pytest.approx(np.sin(0.5) + 0.25)


@pytest.mark.parametrize("kwargs, message", [
    (dict(states=["x", "v"], equations=["v"]), "2 states ['x', 'v'] but 1 equations"),
    (dict(states=["x"], equations=["-k*x"]), "unknown name 'k'"),
    (dict(states=["t"], equations=["1"]), "state name 't' is reserved"),
    (dict(states=["x"], equations=["-x"], parameters={"x": 1.0}), "used both as state and as parameter"),
    (dict(states=["x"], equations=["-x"], initial_state=[1.0, 2.0]), "give one value per state"),
    (dict(states=["x y"], equations=["1"]), "is not a valid identifier"),
    (dict(states=["x"], equations=["x.__class__"]), "attribute access"),
])
def test_expression_ode_constructor_errors_name_the_fix(kwargs, message):
    with pytest.raises(ExpressionError if "initial_state" not in kwargs else jx.JaxonomyError) as info:
        ExpressionODE(name="ode", **kwargs)
    assert message in str(info.value)
    assert "ExpressionODE 'ode'" in str(info.value)


def test_blocks_are_in_the_catalog():
    blocks = jx.library.catalog()
    assert blocks["ExpressionODE"].category == "dynamics"
    assert {p.name for p in blocks["Expression"].parameters} == {"expression", "inputs", "parameters"}
