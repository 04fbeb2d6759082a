"""The engine snippets of the seed README, each checked against a reference."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx


class VanDerPol(jx.LeafSystem):
    def __init__(self, mu=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mu", mu)
        self.declare_continuous_state(default_value=jnp.array([0.0, 2.0]), ode=self._ode)
        self.declare_continuous_state_output(name="x")

    def _ode(self, time, state, *inputs, **params):
        x, mu = state.continuous_state, params["mu"]
        return jnp.array([x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]])


class BouncingBall(jx.LeafSystem):
    def __init__(self, g=9.81, e=0.8, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", g)
        self.declare_dynamic_parameter("e", e)
        self.declare_continuous_state(default_value=jnp.array([5.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output(name="state")
        self.declare_zero_crossing(guard=self._hit_ground, reset_map=self._bounce,
                                   direction="positive_then_non_positive")

    def _ode(self, time, state, *inputs, **params):
        v = state.continuous_state[1]
        return jnp.array([v, -params["g"]])

    def _hit_ground(self, time, state, *inputs, **params):
        return state.continuous_state[0]

    def _bounce(self, time, state, *inputs, **params):
        x, v = state.continuous_state
        return state.with_continuous_state(jnp.array([0.0, -params["e"] * v]))


class SpringDamper(jx.LeafSystem):
    def __init__(self, k=1.0, c=0.3, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_dynamic_parameter("c", c)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=self._ode)

    def _ode(self, time, state, *inputs, **params):
        x, v = state.continuous_state
        return jnp.array([v, -params["k"] * x - params["c"] * v])


class SpringMass(jx.LeafSystem):
    def __init__(self, mass=1.0, damping=0.1, stiffness=10.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mass", mass)
        self.declare_dynamic_parameter("damping", damping)
        self.declare_dynamic_parameter("stiffness", stiffness)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output(name="x")

    def _ode(self, time, state, *inputs, **params):
        x, v = state.continuous_state
        a = -(params["stiffness"] * x + params["damping"] * v) / params["mass"]
        return jnp.array([v, a])


def bounce_times(h0: float, g: float, e: float, n: int) -> np.ndarray:
    """Analytic impact times of a ball dropped from rest at height h0."""
    v = np.sqrt(2 * g * h0)
    times = [v / g]
    for k in range(1, n):
        times.append(times[-1] + 2 * v * e**k / g)
    return np.array(times)


def test_van_der_pol_quick_start_matches_scipy():
    builder = jx.DiagramBuilder()
    vdp = builder.add(VanDerPol(mu=2.0, name="vdp"))
    diagram = builder.build()
    results = jx.simulate(
        diagram, diagram.create_context(), (0.0, 20.0),
        options=jx.SimulatorOptions(buffer_length=4000),
        recorded_signals={"x": vdp.output_ports[0]},
    )
    x = results.outputs["x"]
    assert x.ndim == 2 and x.shape[1] == 2 and x.shape[0] == results.time.shape[0]
    ref = solve_ivp(lambda t, y: [y[1], 2.0 * (1 - y[0] ** 2) * y[1] - y[0]], (0, 20), [0.0, 2.0],
                    method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    err = np.max(np.abs(x - ref.sol(results.time).T))
    assert err < 1e-4, err  # rtol 1e-6 over 20 s of a limit cycle


def test_bouncing_ball_event_times_match_analytic():
    builder = jx.DiagramBuilder()
    ball = builder.add(BouncingBall(g=9.81, e=0.85, name="ball"))
    diagram = builder.build()
    results = jx.simulate(diagram, diagram.create_context(), (0.0, 8.0),
                          recorded_signals={"state": ball.output_ports[0]})
    t = results.time
    jumps = t[1:][np.diff(t) == 0]
    expected = bounce_times(5.0, 9.81, 0.85, 10)
    expected = expected[expected < 8.0]
    assert len(jumps) == len(expected)
    np.testing.assert_allclose(jumps, expected, atol=1e-9, rtol=0)
    assert results.stats.events == len(expected)
    # After each bounce the height is reset to 0 and the velocity reversed and scaled by e.
    state = results.outputs["state"]
    k = np.nonzero(np.diff(t) == 0)[0][0]
    assert state[k + 1, 0] == 0.0
    np.testing.assert_allclose(state[k + 1, 1], -0.85 * state[k, 1], rtol=1e-12)


def test_parameter_identification_recovers_k_and_c():
    sd = SpringDamper(name="sd")
    opts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=200)

    def final_state(theta):
        ctx = sd.create_context()
        ctx.parameters["k"], ctx.parameters["c"] = theta["k"], theta["c"]
        res = jx.simulate(sd, ctx, (0.0, 1.5), options=opts)
        return res.context.continuous_state

    target = jax.lax.stop_gradient(final_state({"k": 4.0, "c": 0.5}))
    loss = lambda theta: jnp.sum((final_state(theta) - target) ** 2)  # noqa: E731
    theta = {"k": 1.0, "c": 0.1}
    opt = optax.adam(2e-1)
    state = opt.init(theta)
    grad_fn = jax.jit(jax.grad(loss))
    for _ in range(300):
        updates, state = opt.update(grad_fn(theta), state)
        theta = optax.apply_updates(theta, updates)
    assert abs(float(theta["k"]) - 4.0) < 1e-3
    assert abs(float(theta["c"]) - 0.5) < 1e-3


def test_sensitivity_gradient_matches_finite_differences():
    plant = SpringMass(name="plant")
    grad_opts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=200)

    def final_position(theta):
        ctx = plant.create_context()
        for name, value in theta.items():
            ctx.parameters[name] = value
        res = jx.simulate(plant, ctx, (0.0, 5.0), options=grad_opts)
        return res.context.continuous_state[0]

    theta = {"mass": 1.0, "damping": 0.1, "stiffness": 10.0}
    grads = jax.grad(final_position)(theta)

    def analytic(m, c, k, t=5.0):
        wn = np.sqrt(k / m)
        z = c / (2 * np.sqrt(k * m))
        wd = wn * np.sqrt(1 - z * z)
        return np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))

    eps = 1e-6
    base = dict(mass=1.0, damping=0.1, stiffness=10.0)
    keys = {"mass": "m", "damping": "c", "stiffness": "k"}
    for name in theta:
        up = {keys[k]: v + (eps if k == name else 0) for k, v in base.items()}
        dn = {keys[k]: v - (eps if k == name else 0) for k, v in base.items()}
        fd = (analytic(**up) - analytic(**dn)) / (2 * eps)
        assert abs(float(grads[name]) - fd) < 1e-4 * max(1.0, abs(fd)), (name, grads[name], fd)


def test_thousand_member_batch_matches_analytic():
    builder = jx.DiagramBuilder()
    plant_b = builder.add(SpringMass(name="plant"))
    diagram = builder.build()
    masses = jnp.linspace(0.5, 2.0, 1000)
    results = jx.simulate_batch(
        diagram, t_span=(0.0, 5.0),
        param_batches={"plant.mass": masses},
        options=jx.SimulatorOptions(math_backend="jax", max_major_steps=200),
        recorded_signals={"x": plant_b.output_ports[0]},
    )
    x = results.outputs["x"]
    assert x.shape[0] == 1000 and x.shape[2] == 2 and x.shape[1] == results.time.shape[0]
    # Final states are exact per member (not resampled).
    final = np.asarray(results.final_states[0].continuous_state)
    for k in (0, 499, 999):
        m = float(masses[k])
        ref = solve_ivp(lambda t, y: [y[1], -(10.0 * y[0] + 0.1 * y[1]) / m], (0, 5), [1.0, 0.0],
                        rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(final[k], ref.y[:, -1], atol=1e-5)
    # The first member's grid is its own: no resampling error there.
    ref0 = solve_ivp(lambda t, y: [y[1], -(10.0 * y[0] + 0.1 * y[1]) / 0.5], (0, 5), [1.0, 0.0],
                     rtol=1e-12, atol=1e-12, dense_output=True)
    np.testing.assert_allclose(x[0], ref0.sol(results.time).T, atol=1e-5)


@pytest.mark.parametrize("e", [0.8, 0.9])
def test_bouncing_ball_gradient_through_events_matches_analytic(e):
    ball = BouncingBall(name="ball")
    opts = jx.SimulatorOptions(enable_autodiff=True)
    T = 4.0

    def final(theta):
        ctx = ball.create_context()
        ctx.parameters["g"], ctx.parameters["e"] = theta[0], theta[1]
        return jx.simulate(ball, ctx, (0.0, T), options=opts).context.continuous_state

    n = int(np.sum(bounce_times(5.0, 9.81, e, 20) < T))  # bounces before T (same near theta)

    def analytic(theta):
        g, e = theta[0], theta[1]
        v = jnp.sqrt(2 * g * 5.0)
        t_k, launch = v / g, v
        for _ in range(1, n):
            launch = launch * e
            t_k = t_k + 2 * launch / g
        launch = launch * e
        s = T - t_k
        return jnp.stack([launch * s - 0.5 * g * s**2, launch - g * s])

    theta = jnp.array([9.81, e])
    np.testing.assert_allclose(final(theta), analytic(theta), atol=1e-8)
    jac = jax.jacrev(final)(theta)
    ref = jax.jacfwd(analytic)(theta)
    np.testing.assert_allclose(jac, ref, rtol=1e-6, atol=1e-6)
