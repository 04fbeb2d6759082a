"""Reverse-mode gradients through `simulate` do not depend on how equinox's bounded loop
nests its checkpoints (`max_checkpoints`): each equals forward mode (`jax.jacfwd`, the
phased loop, no recomputation) and a closed form, for a time event, a state event (a
bouncing ball) and a periodic update.

The backward pass recomputes every checkpointed chunk of steps in another XLA program,
from the carry saved at the chunk's start. A recomputation that takes another discrete
path (an event firing twice, one ulp apart) ends its chunk away from the carry saved
for the next one, and the gradient misses those steps: a time event gave 0.151 for
exp(-2) = 0.1353 with max_checkpoints=8 (hybrid_loop.py, `_needs_margin`; the fast
case, run by default, is `test_reverse_mode_gradient_across_a_time_event_matches_forward_mode`).
max_checkpoints = max_steps is a single level; smaller counts nest 2 to 7.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx

COUNTS = [2, 4, 8, 16, None]  # None: max_checkpoints = max_steps, a single level


class TimeEvent(jx.LeafSystem):
    """x' = -x with an event at t = 0.3 that only counts (x[1] += 1): d x0(2)/d x0(0) = exp(-2)."""

    def __init__(self, direction="crosses_zero", **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]),
                                      ode=lambda t, s: jnp.array([-s.continuous_state[0], 0.0]))
        self.declare_zero_crossing(lambda t, s: t - 0.3,
                                   lambda t, s: s.with_continuous_state(s.continuous_state.at[1].add(1.0)),
                                   direction=direction)


class Ball(jx.LeafSystem):
    """Dropped from 5 m, restitution e: the height at t = 2.5 is after its first bounce."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", 9.81)
        self.declare_continuous_state(default_value=jnp.array([5.0, 0.0]),
                                      ode=lambda t, s, g: jnp.array([s.continuous_state[1], -g]))
        self.declare_zero_crossing(lambda t, s, g: s.continuous_state[0],
                                   lambda t, s, g: s.with_continuous_state(
                                       jnp.array([0.0, -0.85 * s.continuous_state[1]])),
                                   direction="positive_then_non_positive")


class Sampled(jx.LeafSystem):
    """x' = -x + d, with d <- x / 2 every 0.25 s from t = 0: over each period x is multiplied by
    r = (1 + exp(-0.25)) / 2, so x(2) = r**8 x(0) (the tick at t = 2 changes d only)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_discrete_state(default_value=jnp.array(0.0))
        self.declare_continuous_state(default_value=jnp.array([1.0]),
                                      ode=lambda t, s: -s.continuous_state + s.discrete_state)
        self.declare_periodic_update(lambda t, s: 0.5 * s.continuous_state[0], period=0.25, offset=0.0)


def _time_event(options, direction="crosses_zero"):
    blk = TimeEvent(direction)
    ctx = blk.create_context()

    def final(x0):
        c = ctx.with_continuous_state(jnp.stack([x0, 0.0]))
        return jx.simulate(blk, c, (0.0, 2.0), options=options).context.continuous_state[0]

    return final, 1.0, np.exp(-2.0)


def _ball(options):
    blk = Ball()
    ctx = blk.create_context()

    def final(g):
        return jx.simulate(blk, ctx.with_parameter("g", g), (0.0, 2.5), options=options).context.continuous_state[0]

    # Bounce at t1 = sqrt(2 h0 / g) with speed v = sqrt(2 g h0); then h(t) = e v s - g s^2 / 2, s = t - t1.
    def closed(g, h0=5.0, e=0.85, t=2.5):
        t1 = np.sqrt(2 * h0 / g)
        s = t - t1
        return e * np.sqrt(2 * g * h0) * s - 0.5 * g * s**2

    dg = 1e-5
    return final, 9.81, (closed(9.81 + dg) - closed(9.81 - dg)) / (2 * dg)


def _sampled(options):
    blk = Sampled()
    ctx = blk.create_context()

    def final(x0):
        return jx.simulate(blk, ctx.with_continuous_state(jnp.stack([x0])), (0.0, 2.0),
                           options=options).context.continuous_state[0]

    return final, 1.0, (0.5 * (1 + np.exp(-0.25))) ** 8


MODELS = {"time_event": _time_event, "ball": _ball, "sampled": _sampled}


# Iterations per run (steps, ticks, events): 25 for the time event, 52 for the ball (its
# steps capped at 0.05 s so the loop nests), 65 for the periodic update.
MAX_STEPS = {"time_event": 64, "ball": 128, "sampled": 128}


def _options(model, count):
    # The time event at rtol=1e-8 has the steps on which the recomputed event time rounded
    # one ulp short (at 1e-10 it happened not to).
    tol = dict(rtol=1e-8, atol=1e-10) if model == "time_event" else dict(rtol=1e-10, atol=1e-12)
    return jx.SimulatorOptions(**tol, enable_autodiff=True, max_steps=MAX_STEPS[model],
                               max_checkpoints=count or MAX_STEPS[model],
                               max_minor_step_size=0.05 if model == "ball" else None)


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(MODELS))
def test_reverse_mode_gradients_match_forward_mode_for_every_checkpoint_count(model):
    final, x, closed = MODELS[model](_options(model, 8))
    forward = float(jax.jacfwd(final)(x))
    np.testing.assert_allclose(forward, closed, rtol=1e-6)
    for count in COUNTS:
        final, _, _ = MODELS[model](_options(model, count))
        np.testing.assert_allclose(float(jax.grad(final)(x)), forward, rtol=1e-8, err_msg=f"max_checkpoints={count}")


def test_reverse_mode_gradient_across_a_time_event_matches_forward_mode():
    """x' = -x with an event at t = 0.3 that only counts (x[1] += 1): d x0(2) / d x0(0) = exp(-2)
    whatever the event. Reverse mode gave it with one checkpoint level (max_steps=64,
    max_checkpoints=64) and was 11-13% off with nested levels (max_checkpoints=8: 0.1510; the
    default: 0.1534): the backward pass recomputed the event step with t_a + theta * h rounded
    one ulp short, the guard read -5.5e-17 there and fired again. The event time now sits a
    few ulps into the triggered side (hybrid_loop.py, `_needs_margin`)."""
    opts = jx.SimulatorOptions(rtol=1e-8, atol=1e-10, enable_autodiff=True, max_steps=64, max_checkpoints=8)
    final, x0, expected = _time_event(opts, "negative_then_non_negative")
    np.testing.assert_allclose(float(jax.grad(final)(x0)), expected, rtol=1e-6)
