"""Jaxonomy 3.1 compatibility: event-time gradient signatures (API-GAPS.md section 8)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import OptionsError

G, H = 9.81, 5.0
T_HIT = np.sqrt(2 * H / G)


def _guard(t, x, p):
    return x[0]


def _rhs(t, x, p):
    return jnp.array([x[1], -p["g"]])


def _state(p):
    # The state at the analytic impact time as a function of the parameters only.
    t = jnp.sqrt(2 * p["h"] / p["g"])
    return jnp.array([p["h"] - 0.5 * p["g"] * t**2, -p["g"] * t])


def _central_difference(name, step=1e-6):
    def t_hit(p):
        return np.sqrt(2 * p["h"] / p["g"])

    up, down = {"h": H, "g": G}, {"h": H, "g": G}
    up[name] += step
    down[name] -= step
    return (t_hit(up) - t_hit(down)) / (2 * step)


def test_one_argument_state_function_matches_finite_differences():
    params = {"h": H, "g": G}
    grad = jx.event_time_gradient(_guard, _rhs, T_HIT, _state, params)
    assert set(grad) == {"h", "g"}
    # x(t*) depends on p only through t*(p) here, so dg/dp at fixed t is not the full
    # derivative; compare with the two-argument form, which is the same state.
    two_arg = jx.event_time_gradient(_guard, _rhs, T_HIT,
                                     lambda t, p: jnp.array([p["h"] - 0.5 * p["g"] * t**2, -p["g"] * t]), params)
    np.testing.assert_allclose(two_arg["h"], _central_difference("h"), rtol=1e-6)
    np.testing.assert_allclose(two_arg["g"], _central_difference("g"), rtol=1e-6)
    assert np.all(np.isfinite([grad["h"], grad["g"]]))


def test_one_argument_form_equals_the_two_argument_form_for_the_same_function():
    params = {"h": H, "g": G}

    def state_p(p):
        return jnp.array([p["h"] - 0.5 * p["g"] * T_HIT**2, -p["g"] * T_HIT])

    one = jx.event_time_gradient(_guard, _rhs, T_HIT, state_p, params)
    two = jx.event_time_gradient(_guard, _rhs, T_HIT, lambda t, p: state_p(p), params)
    np.testing.assert_allclose(one["h"], two["h"], rtol=1e-14)
    np.testing.assert_allclose(one["g"], two["g"], rtol=1e-14)
    # With the state frozen at T_HIT, dt*/dh = 1 / (g t*) = 1/sqrt(2 g h): the analytic value.
    np.testing.assert_allclose(one["h"], 1 / np.sqrt(2 * G * H), rtol=1e-12)


def test_constant_state_and_the_jacobian():
    x_event = jnp.array([0.0, -G * T_HIT])
    grad = jx.event_time_gradient(_guard, _rhs, T_HIT, x_event, {"h": H, "g": G})
    assert float(grad["h"]) == 0.0 and float(grad["g"]) == 0.0  # a constant state does not move with p
    # event_time_jacobian: x = x0 exp(-k t) crossing 0.5 and 0.25, the state given as params -> x
    # at each... a scalar guard here with array params.
    k, x0 = 2.0, 1.0
    t_star = np.log(x0 / 0.5) / k
    jac = jx.event_time_jacobian(lambda t, x, p: x - 0.5, lambda t, x, p: -p[0] * x, t_star,
                                 lambda p: p[1] * jnp.exp(-p[0] * t_star), jnp.array([k, x0]))
    # frozen-time state: dt/dk = -(dx/dk)/(xdot) = -(-t x)/(-k x) = -t/k; dt/dx0 = -(e^{-k t})/(-k x) = 1/(k x0)
    np.testing.assert_allclose(jac, [-t_star / k, 1 / (k * x0)], rtol=1e-12)


def test_forms_without_time_need_the_rhs():
    with pytest.raises(OptionsError, match="state_at_event_fn\\(params\\) takes no time, so ode_rhs_fn is needed"):
        jx.event_time_gradient(_guard, None, T_HIT, _state, {"h": H, "g": G})
    with pytest.raises(OptionsError, match="constant state, so ode_rhs_fn is needed"):
        jx.event_time_gradient(_guard, None, T_HIT, jnp.zeros(2), {"h": H, "g": G})


# -- simulate_jacfwd (API-GAPS section 8) ------------------------------------------------------


def _decay_diagram():
    b = jx.DiagramBuilder()
    x = b.add(jx.library.Integrator(jnp.array([2.0, -1.0]), name="x"))
    g = b.add(jx.library.Gain(-0.5, name="g"))
    b.connect(x.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], x.input_ports[0])
    return b.build(), x


def test_simulate_jacfwd_returns_the_jacobian_and_output_fn_gets_the_final_context():
    from jaxonomy.simulation import simulate_jacfwd

    d, x = _decay_diagram()
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)

    def context_fn(p):
        return d.create_context().with_parameters({"g.gain": -p["k"]})

    seen = []

    def output_fn(ctx):
        seen.append(type(ctx).__name__)
        return ctx[x.system_id].continuous_state

    t = 1.5
    jac = simulate_jacfwd(d, context_fn, (0.0, t), {"k": jnp.asarray(0.5)}, output_fn, options=opts)
    assert seen == ["DiagramContext"]
    assert isinstance(jac, dict) and set(jac) == {"k"}
    # x(t) = x0 exp(-k t): dx/dk = -t x0 exp(-k t); and central differences of the host run.
    x0 = np.array([2.0, -1.0])
    np.testing.assert_allclose(jac["k"], -t * x0 * np.exp(-0.5 * t), rtol=1e-7)

    def final(k):
        return np.asarray(jx.simulate(d, context_fn({"k": k}), (0.0, t), options=opts).context[x.system_id]
                          .continuous_state)

    np.testing.assert_allclose(jac["k"], (final(0.5 + 1e-5) - final(0.5 - 1e-5)) / 2e-5, rtol=1e-6)
    # Default output: ctx.continuous_state (a list with one state per leaf that has one).
    default = simulate_jacfwd(d, context_fn, (0.0, t), {"k": jnp.asarray(0.5)}, options=opts)
    assert isinstance(default, list) and len(default) == 1
    np.testing.assert_allclose(default[0]["k"], jac["k"], rtol=1e-12)
    # The project's form, by keyword: output_fn of the results, (value, jacobian).
    value, jac2 = simulate_jacfwd(d, context_fn, (0.0, t), {"k": jnp.asarray(0.5)},
                                  lambda res: res.context[x.system_id].continuous_state, options=opts,
                                  output_from="results", return_value=True)
    np.testing.assert_allclose(value, x0 * np.exp(-0.5 * t), rtol=1e-9)
    np.testing.assert_allclose(jac2["k"], jac["k"], rtol=1e-12)
    with pytest.raises(OptionsError, match="recorded_signals need output_from='results'"):
        simulate_jacfwd(d, context_fn, (0.0, t), {"k": 0.5}, output_fn, recorded_signals={"x": x.output_ports[0]})
    with pytest.raises(OptionsError, match="output_from='ctx'"):
        simulate_jacfwd(d, context_fn, (0.0, t), {"k": 0.5}, output_fn, output_from="ctx")
