"""Event-time gradients, each against an analytic derivative or finite differences."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ShapeError
from jaxonomy.simulation import event_gradients
from jaxonomy.simulation.event_gradients import (
    event_time_gradient,
    event_time_jacobian,
    event_times_gradient,
    multi_event_time_gradient,
    simulate_with_event_time_grad,
    vmap_event_time_gradient,
    vmap_event_times_gradient,
)

H, G, E = 5.0, 9.81, 0.8


# -- falling body: x = (height, velocity), dropped from rest at height h ------------------

def _fall_guard(t, x, p):
    return x[0]


def _fall_rhs(t, x, p):
    return jnp.array([x[1], -p["g"]])


def _fall_state(t, p):
    return jnp.array([p["h"] - 0.5 * p["g"] * t**2, -p["g"] * t])


def _fall_reference(h, g):
    """t* = sqrt(2h/g): dt*/dh = 1/sqrt(2gh), dt*/dg = -sqrt(2h/g)/(2g)."""
    return np.sqrt(2 * h / g), 1 / np.sqrt(2 * g * h), -np.sqrt(2 * h / g) / (2 * g)


def test_falling_body_gradient_matches_analytic():
    t_star, ref_h, ref_g = _fall_reference(H, G)
    grad = event_time_gradient(_fall_guard, _fall_rhs, t_star, _fall_state, {"h": H, "g": G})
    assert set(grad) == {"h", "g"}
    np.testing.assert_allclose([grad["h"], grad["g"]], [ref_h, ref_g], rtol=1e-12)


def test_velocity_from_the_trajectory_when_no_rhs_is_given():
    t_star, ref_h, ref_g = _fall_reference(H, G)
    grad = event_time_gradient(_fall_guard, None, t_star, _fall_state, {"h": H, "g": G})
    np.testing.assert_allclose([grad["h"], grad["g"]], [ref_h, ref_g], rtol=1e-12)


def test_flat_array_params_give_an_array_gradient():
    t_star, ref_h, ref_g = _fall_reference(H, G)
    grad = event_time_gradient(lambda t, x, p: x[0], lambda t, x, p: jnp.array([x[1], -p[1]]), t_star,
                               lambda t, p: jnp.array([p[0] - 0.5 * p[1] * t**2, -p[1] * t]),
                               jnp.array([H, G]))
    assert grad.shape == (2,)
    np.testing.assert_allclose(grad, [ref_h, ref_g], rtol=1e-12)


# -- linear decay x0 exp(-k t) crossing c: t* = ln(x0/c)/k --------------------------------

def _decay_state(t, p):
    return p[0] * jnp.exp(-p[1] * t)


def _decay_rhs(t, x, p):
    return -p[1] * x


def _decay_reference(x0, k, c):
    t = np.log(x0 / c) / k
    return t, np.array([1 / (k * x0), -t / k, -1 / (k * c)])


def test_linear_decay_threshold_matches_analytic():
    x0, k, c = 3.0, 0.7, 0.4
    t_star, ref = _decay_reference(x0, k, c)
    grad = event_time_gradient(lambda t, x, p: x - p[2], _decay_rhs, t_star, _decay_state,
                               jnp.array([x0, k, c]))
    np.testing.assert_allclose(grad, ref, rtol=1e-12)


def test_jacobian_of_a_vector_guard_matches_analytic():
    x0, k = 3.0, 0.7
    levels = np.array([1.0, 0.4, 0.1])
    times = np.log(x0 / levels) / k
    jac = event_time_jacobian(lambda t, x, p: x - jnp.asarray(levels), _decay_rhs, times, _decay_state,
                              jnp.array([x0, k]))
    ref = np.array([_decay_reference(x0, k, c)[1][:2] for c in levels])
    assert jac.shape == (3, 2)
    np.testing.assert_allclose(jac, ref, rtol=1e-12)


def test_jacobian_keeps_the_params_structure():
    x0, k = 3.0, 0.7
    levels = np.array([1.0, 0.4])
    times = np.log(x0 / levels) / k
    jac = event_time_jacobian(lambda t, x, p: x - jnp.asarray(levels), lambda t, x, p: -p["k"] * x, times,
                              lambda t, p: p["x0"] * jnp.exp(-p["k"] * t), {"x0": x0, "k": k})
    assert jac["k"].shape == (2,)
    np.testing.assert_allclose(jac["k"], -times / k, rtol=1e-12)
    np.testing.assert_allclose(jac["x0"], 1 / (k * x0), rtol=1e-12)


# -- several events -----------------------------------------------------------------------

def test_shared_guard_at_several_times_matches_analytic():
    # sin(w t) = a at t = asin(a)/w + 2 pi n / w (rising) and (pi - asin(a))/w (falling).
    w, a = 2.0, 0.3
    s = np.arcsin(a)
    times = np.array([s, np.pi - s, s + 2 * np.pi]) / w
    grad = event_times_gradient(lambda t, x, p: x - p["a"], lambda t, x, p: p["w"] * jnp.cos(p["w"] * t), times,
                                lambda t, p: jnp.sin(p["w"] * t), {"w": w, "a": a})
    np.testing.assert_allclose(grad["w"], -times / w, rtol=1e-12)
    dt_da = np.array([1, -1, 1]) / (w * np.sqrt(1 - a * a))
    np.testing.assert_allclose(grad["a"], dt_da, rtol=1e-12)


def test_one_guard_per_event():
    # The falling body passes height h/2 at t = sqrt(h/g), then the ground at sqrt(2h/g).
    guards = [lambda t, x, p: x[0] - 0.5 * p["h"], _fall_guard]
    t_half, t_ground = np.sqrt(H / G), np.sqrt(2 * H / G)
    grad = event_times_gradient(guards, _fall_rhs, [t_half, t_ground], _fall_state, {"h": H, "g": G})
    np.testing.assert_allclose(grad["h"], [0.5 / np.sqrt(H * G), 1 / np.sqrt(2 * G * H)], rtol=1e-12)
    np.testing.assert_allclose(grad["g"], [-t_half / (2 * G), -t_ground / (2 * G)], rtol=1e-12)


# -- a chain of events: the bouncing ball --------------------------------------------------

def _ball_flow(t, s, x, p):
    dt = t - s
    return jnp.array([x[0] + x[1] * dt - 0.5 * p["g"] * dt**2, x[1] - p["g"] * dt])


def _ball_reset(t, x, p):
    return jnp.array([0.0, -p["e"] * x[1]])


def _ball_initial(p):
    return jnp.array([p["h"], 0.0])


def _bounce_reference(h, g, e, n):
    """t_k = a (1 + 2 S_k), a = sqrt(2h/g), S_k = e + ... + e^(k-1), and its partials by hand."""
    a = np.sqrt(2 * h / g)
    k = np.arange(1, n + 1)
    s = np.array([sum(e**j for j in range(1, m)) for m in k])
    ds_de = np.array([sum(j * e ** (j - 1) for j in range(1, m)) for m in k])
    times = a * (1 + 2 * s)
    return times, {"h": times / (2 * h), "g": -times / (2 * g), "e": 2 * a * ds_de}


def _chain(times, params, **kwargs):
    return multi_event_time_gradient(_ball_fall_guard, _ball_flow, _ball_reset, times, _ball_initial, params,
                                     **kwargs)


def _ball_fall_guard(t, x, p):
    return x[0]


@pytest.mark.parametrize("e", [0.8, 0.5])
def test_bouncing_ball_chain_matches_analytic(e):
    times, ref = _bounce_reference(H, G, e, 4)
    grad = _chain(times, {"h": H, "g": G, "e": e})
    for name in ("h", "g", "e"):
        assert grad[name].shape == (4,)
        np.testing.assert_allclose(grad[name], ref[name], rtol=1e-11, atol=1e-13, err_msg=name)
    # Treating each bounce on its own, with the earlier times frozen, misses the chain.
    assert abs(grad["e"][0]) < 1e-14 and grad["e"][1] > 1.0


def test_newton_steps_polish_approximate_event_times():
    times, ref = _bounce_reference(H, G, E, 3)
    grad = _chain(times + np.array([2e-3, -3e-3, 1e-3]), {"h": H, "g": G, "e": E}, newton_steps=6)
    np.testing.assert_allclose(grad["e"], ref["e"], rtol=1e-10, atol=1e-13)
    unpolished = _chain(times + 2e-3, {"h": H, "g": G, "e": E})
    assert np.max(np.abs(unpolished["g"] - ref["g"])) > 1e-5  # the polish is what made it exact


class BouncingBall(jx.LeafSystem):
    def __init__(self, h=H, g=G, e=E, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", g)
        self.declare_dynamic_parameter("e", e)
        self.declare_continuous_state(default_value=jnp.array([h, 0.0]), ode=self._ode)
        self.declare_zero_crossing(guard=lambda t, s, **p: s.continuous_state[0], reset_map=self._bounce,
                                   direction="positive_then_non_positive")
        self.declare_continuous_state_output(name="state")

    def _ode(self, time, state, **params):
        return jnp.array([state.continuous_state[1], -params["g"]])

    def _bounce(self, time, state, **params):
        return state.with_continuous_state(jnp.array([0.0, -params["e"] * state.continuous_state[1]]))


def test_bouncing_ball_chain_matches_finite_differences_of_simulated_bounces():
    ball = BouncingBall(name="ball")
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)

    def bounce_times(p):
        ctx = ball.create_context().with_continuous_state(jnp.array([p["h"], 0.0]))
        ctx.parameters["g"], ctx.parameters["e"] = p["g"], p["e"]
        res = jx.simulate(ball, ctx, (0.0, 5.5), options=opts, recorded_signals={"s": ball.output_ports[0]})
        t = np.asarray(res.time)
        return t[1:][np.diff(t) == 0]

    base = {"h": H, "g": G, "e": E}
    times = bounce_times(base)
    assert len(times) == 4
    grad = _chain(times, base)
    step = 1e-5
    for name in base:
        up = bounce_times({**base, name: base[name] + step})
        down = bounce_times({**base, name: base[name] - step})
        fd = (up - down) / (2 * step)
        np.testing.assert_allclose(grad[name], fd, rtol=1e-6, atol=1e-8, err_msg=name)


def _drag_rhs(t, x, p):
    return jnp.array([x[1], -p["g"] - p["c"] * x[1]])


def _drag_flow(t, s, x, p):
    """The flow of a ball with linear drag, by diffrax (forward-mode differentiable in s, t, x and p)."""
    import diffrax

    sol = diffrax.diffeqsolve(diffrax.ODETerm(lambda t, y, a: _drag_rhs(t, y, a)), diffrax.Tsit5(), s, t,
                              (t - s) / 16, x, args=p, saveat=diffrax.SaveAt(t1=True),
                              stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-12),
                              adjoint=diffrax.ForwardMode(), max_steps=1024)
    return sol.ys[-1]


class DragBall(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, value in {"g": G, "e": E, "c": 0.3}.items():
            self.declare_dynamic_parameter(name, value)
        self.declare_continuous_state(default_value=jnp.array([H, 0.0]),
                                      ode=lambda t, s, **p: _drag_rhs(t, s.continuous_state, p))
        self.declare_zero_crossing(guard=lambda t, s, **p: s.continuous_state[0], reset_map=self._bounce,
                                   direction="positive_then_non_positive")
        self.declare_continuous_state_output(name="state")

    def _bounce(self, time, state, **params):
        return state.with_continuous_state(jnp.array([0.0, -params["e"] * state.continuous_state[1]]))


@pytest.mark.slow  # about 8 s: diffrax compiles a nested forward-mode solve per segment
def test_chain_with_a_numerical_flow_matches_finite_differences_of_the_simulator():
    ball = DragBall(name="ball")
    opts = jx.SimulatorOptions(rtol=1e-11, atol=1e-12)

    def bounce_times(p):
        ctx = ball.create_context()
        for name, value in p.items():
            ctx.parameters[name] = value
        res = jx.simulate(ball, ctx, (0.0, 3.0), options=opts, recorded_signals={"s": ball.output_ports[0]})
        t = np.asarray(res.time)
        return t[1:][np.diff(t) == 0]

    base = {"g": G, "e": E, "c": 0.3}
    times = bounce_times(base)
    assert len(times) == 2
    grad = jax.jit(lambda ts, p: multi_event_time_gradient(_ball_fall_guard, _drag_flow, _ball_reset, ts,
                                                           lambda q: jnp.array([H, 0.0]), p))(times, base)
    step = 1e-5
    for name in base:
        fd = (bounce_times({**base, name: base[name] + step}) - bounce_times({**base, name: base[name] - step})) / (
            2 * step)
        np.testing.assert_allclose(grad[name], fd, rtol=1e-6, atol=1e-8, err_msg=name)


# -- batched ------------------------------------------------------------------------------

def test_vmap_gradient_equals_a_loop():
    hs, gs = np.array([1.0, 2.5, 5.0]), np.array([9.81, 3.7, 24.8])
    ts = np.sqrt(2 * hs / gs)
    batched = vmap_event_time_gradient(_fall_guard, _fall_rhs, ts, _fall_state, {"h": hs, "g": gs})
    for i in range(3):
        one = event_time_gradient(_fall_guard, _fall_rhs, ts[i], _fall_state, {"h": hs[i], "g": gs[i]})
        np.testing.assert_allclose(batched["h"][i], one["h"], rtol=1e-14)
        np.testing.assert_allclose(batched["g"][i], one["g"], rtol=1e-14)
    np.testing.assert_allclose(batched["h"], 1 / np.sqrt(2 * gs * hs), rtol=1e-12)


def test_vmap_times_gradient_equals_a_loop():
    ks = np.array([0.5, 1.0, 2.0])
    params = np.stack([np.full(3, 3.0), ks], axis=1)  # rows (x0, k)
    levels = jnp.array([1.0, 0.4])
    times = np.log(3.0 / np.asarray(levels))[None, :] / ks[:, None]
    guard = lambda t, x, p: x - 1.0  # noqa: E731
    guards = [guard, lambda t, x, p: x - 0.4]
    batched = vmap_event_times_gradient(guards, _decay_rhs, times, _decay_state, params)
    assert batched.shape == (3, 2, 2)
    for i in range(3):
        one = event_times_gradient(guards, _decay_rhs, times[i], _decay_state, params[i])
        np.testing.assert_allclose(batched[i], one, rtol=1e-14)
    np.testing.assert_allclose(batched[:, :, 1], -times / ks[:, None], rtol=1e-12)


# -- through the simulator ----------------------------------------------------------------

class Falling(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", G)
        self.declare_continuous_state(default_value=jnp.array([H, 0.0]), ode=self._ode)
        self.declare_continuous_state_output(name="state")
        self.declare_zero_crossing(lambda t, s, **p: s.continuous_state[0], direction="positive_then_non_positive",
                                   terminal=True)

    def _ode(self, time, state, **params):
        return jnp.array([state.continuous_state[1], -params["g"]])


def _falling_context(blk):
    def context_fn(p):
        ctx = blk.create_context()
        ctx.parameters["g"] = p["g"]
        return ctx.with_continuous_state(jnp.array([p["h"], 0.0]))

    return context_fn


def test_simulate_with_event_time_grad_matches_analytic():
    blk = Falling()
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    out = simulate_with_event_time_grad(blk, _falling_context(blk), (0.0, 10.0), {"h": 2.0, "g": G}, options=opts,
                                        recorded_signals={"state": blk.output_ports[0]})
    t_star, ref_h, ref_g = _fall_reference(2.0, G)
    assert out.terminated
    assert abs(out.event_time - t_star) < 1e-10
    assert abs(out.results.time[-1] - t_star) < 1e-10 and abs(out.results.outputs["state"][-1, 0]) < 1e-9
    np.testing.assert_allclose([out.gradient["h"], out.gradient["g"]], [ref_h, ref_g], rtol=1e-8)


def test_simulate_with_event_time_grad_without_a_terminal_event():
    blk = Falling()
    out = simulate_with_event_time_grad(blk, _falling_context(blk), (0.0, 0.5), {"h": 2.0, "g": G})
    assert not out.terminated and out.event_time == 0.5
    assert float(out.gradient["h"]) == 0.0 and float(out.gradient["g"]) == 0.0
    with pytest.raises(jx.JaxonomyError, match=r"final context; keep SimulatorOptions\(return_context=True\)"):
        simulate_with_event_time_grad(blk, _falling_context(blk), (0.0, 0.5), {"h": 2.0, "g": G},
                                      options=jx.SimulatorOptions(return_context=False))


class SlidingBall(jx.LeafSystem):
    """State (y, vy, x, vx): a bouncing ball that also slides; each bounce scales both velocities by e.
    The run ends when x reaches L, so the end time depends on every earlier bounce."""

    def __init__(self, length, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", G)
        self.declare_dynamic_parameter("e", E)
        self.declare_continuous_state(default_value=jnp.array([H, 0.0, 0.0, 1.0]), ode=self._ode)
        self.declare_zero_crossing(lambda t, s, **p: s.continuous_state[0], self._bounce,
                                   direction="positive_then_non_positive")
        self.declare_zero_crossing(lambda t, s, **p: length - s.continuous_state[2],
                                   direction="positive_then_non_positive", terminal=True)

    def _ode(self, time, state, **params):
        _, vy, _, vx = state.continuous_state
        return jnp.array([vy, -params["g"], vx, 0.0])

    def _bounce(self, time, state, **params):
        _, vy, x, vx = state.continuous_state
        return state.with_continuous_state(jnp.array([0.0, -params["e"] * vy, x, params["e"] * vx]))


@pytest.mark.slow
def test_simulate_with_event_time_grad_through_earlier_bounces():
    length = 2.8
    blk = SlidingBall(length)

    def context_fn(p):
        ctx = blk.create_context()
        ctx.parameters["g"], ctx.parameters["e"] = p["g"], p["e"]
        return ctx.with_continuous_state(jnp.array([p["h"], 0.0, 0.0, 1.0]))

    def end_time(p):  # two bounces, then the slide at speed e^2 to x = L
        t1 = jnp.sqrt(2 * p["h"] / p["g"])
        t2 = t1 * (1 + 2 * p["e"])
        return t2 + (length - (t1 + p["e"] * (t2 - t1))) / p["e"] ** 2

    params = {"h": H, "g": G, "e": E}
    out = simulate_with_event_time_grad(blk, context_fn, (0.0, 6.0), params,
                                        options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    assert out.terminated and abs(out.event_time - float(end_time(params))) < 1e-9
    ref = jax.jacfwd(end_time)(params)
    for name in params:
        np.testing.assert_allclose(out.gradient[name], ref[name], rtol=1e-7, err_msg=name)


# -- grazing events and errors ------------------------------------------------------------

def test_tangential_guard_returns_the_eps_bounded_value_with_its_sign():
    # g = a (t - 1) + p: dt*/dp = -1/a. With |a| < eps the denominator becomes eps, sign kept.
    def grad(a, eps):
        return float(event_time_gradient(lambda t, x, p: a * (t - 1.0) + p, None, 1.0, lambda t, p: t, 0.0, eps=eps))

    assert grad(-2.0, 1e-3) == pytest.approx(0.5, rel=1e-14)  # an ordinary crossing: -1/a
    assert grad(-1e-6, 1e-3) == pytest.approx(1e3, rel=1e-14)  # negative slope: denominator -eps
    assert grad(1e-6, 1e-3) == pytest.approx(-1e3, rel=1e-14)
    assert grad(0.0, 1e-3) == pytest.approx(-1e3, rel=1e-14)  # exactly tangent: +eps
    assert np.isfinite(grad(0.0, 1e-30)) and abs(grad(0.0, 1e-30)) == pytest.approx(1e30)


def test_apex_of_a_throw_is_a_grazing_event():
    # The top of a vertical throw, height v^2/(2g) at t = v/g: the guard's time derivative (the velocity) is 0.
    v = 3.0
    g = event_time_gradient(lambda t, x, p: x[0] - v**2 / (2 * G), lambda t, x, p: jnp.array([x[1], -G]), v / G,
                            lambda t, p: jnp.array([p * t - 0.5 * G * t**2, p - G * t]), v)
    assert abs(float(g)) > 1e20


def test_errors_name_the_problem():
    p = {"h": H, "g": G}
    t_star = np.sqrt(2 * H / G)
    with pytest.raises(ShapeError, match=r"t_event must be a scalar, got shape \(2,\); for several events"):
        event_time_gradient(_fall_guard, _fall_rhs, [t_star, t_star], _fall_state, p)
    with pytest.raises(ShapeError, match=r"guard_fn must return a scalar, got shape \(2,\); .*event_time_jacobian"):
        event_time_gradient(lambda t, x, q: x, _fall_rhs, t_star, _fall_state, p)
    with pytest.raises(ShapeError, match="ode_rhs_fn returned shapes .* the right-hand side must have"):
        event_time_gradient(_fall_guard, lambda t, x, q: x[1], t_star, _fall_state, p)
    with pytest.raises(ShapeError, match=r"guard_fn returned shape \(2,\) but t_event has shape \(3,\)"):
        event_time_jacobian(lambda t, x, q: x, _fall_rhs, [1.0, 2.0, 3.0], _fall_state, p)
    with pytest.raises(ShapeError, match="guard_fn has 3 entries but there are 2 event times"):
        event_times_gradient([_fall_guard] * 3, _fall_rhs, [1.0, 2.0], _fall_state, p)
    with pytest.raises(ShapeError, match="reset_fn has 1 entries but there are 2 event times"):
        multi_event_time_gradient(_ball_fall_guard, _ball_flow, [_ball_reset], [1.0, 2.0], _ball_initial,
                                  {"h": H, "g": G, "e": E})
    with pytest.raises(ShapeError, match=r"t_event has 2 members along its leading axis but params has 3"):
        vmap_event_time_gradient(_fall_guard, _fall_rhs, np.ones(2), _fall_state, {"h": np.ones(3), "g": np.ones(3)})
    with pytest.raises(ShapeError, match=r"params: the leading batch sizes differ \(\[2, 3\]\)"):
        vmap_event_time_gradient(_fall_guard, _fall_rhs, np.ones(2), _fall_state, {"h": np.ones(3), "g": np.ones(2)})
    with pytest.raises(ShapeError, match=r"t_events must have shape \(N, K\)"):
        vmap_event_times_gradient(_fall_guard, _fall_rhs, np.ones(3), _fall_state, {"h": np.ones(3), "g": np.ones(3)})


def test_docstring_examples_run():
    result = doctest.testmod(event_gradients, raise_on_error=False)
    assert result.attempted >= 10 and result.failed == 0


def test_docs_example_runs():
    text = (Path(__file__).resolve().parents[2] / "docs" / "event_gradients.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], "docs/event_gradients.md", "exec"), {})


def test_multi_event_time_gradient_names_the_callback_that_is_not_callable():
    with pytest.raises(TypeError, match=r"multi_event_time_gradient: flow_fn must be callables .*guard_fn=lambda t, x, p"):
        multi_event_time_gradient(_ball_fall_guard, [_ball_flow, "not a function"], _ball_reset, [0.5, 1.0],
                                  _ball_initial, {"h": 1.0, "g": 9.81, "e": 0.8})
