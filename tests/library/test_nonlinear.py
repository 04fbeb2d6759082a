"""Nonlinear blocks against NumPy references; located limit crossings; Stop; gradients."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library.base import SourceBlock
from jaxonomy.library.integrators import Integrator
from jaxonomy.library.nonlinear import (
    Backlash,
    DeadZone,
    DeadZoneInverse,
    Quantizer,
    RateLimiter,
    Saturate,
    SoftRateLimiter,
    SoftSaturate,
    Stop,
    soft_dead_zone,
    soft_saturate,
)

T_STOP = 5.234
DT = 0.1


def u_of(t):
    return 1.2 * np.sin(t)


def softplus(x):
    return np.logaddexp(0.0, x)


def soft_clip(x, lo, hi, s):
    return x - softplus(s * (x - hi)) / s + softplus(s * (lo - x)) / s


@pytest.fixture(scope="module")
def run():
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(lambda t: 1.2 * jnp.sin(t), name="src"))
    ceiling = builder.add(SourceBlock(lambda t: 0.3 + 0.1 * t, name="ceiling"))
    blocks = {
        "sat": Saturate(limit=0.5, name="sat"),
        "sat_soft": Saturate(upper_limit=0.5, lower_limit=-0.5, mode="soft", sharpness=8.0, name="sat_soft"),
        "sat_dyn": Saturate(enable_dynamic_upper_limit=True, lower_limit=-0.4, name="sat_dyn"),
        "soft": SoftSaturate(-0.5, 0.5, 20.0, name="soft"),
        "dz": DeadZone(0.5, name="dz"),
        "dz_shift": DeadZone(0.5, output_shifted=True, name="dz_shift"),
        "dz_soft": DeadZone(0.5, mode="soft", sharpness=30.0, output_shifted=True, name="dz_soft"),
        "dzi": DeadZoneInverse(0.2, name="dzi"),
        "q": Quantizer(0.25, name="q"),
        "rl": RateLimiter(DT, upper_limit=0.5, lower_limit=-0.2, name="rl"),
        "srl": SoftRateLimiter(DT, upper_limit=0.5, lower_limit=-0.2, sharpness=50.0, name="srl"),
        "bl": Backlash(width=0.4, dt=DT, name="bl"),
    }
    for blk in blocks.values():
        builder.add(blk)
        builder.connect(src.output_ports[0], blk.input_ports[0])
    builder.connect(ceiling.output_ports[0], blocks["sat_dyn"].input_ports[1])
    pair = builder.add(SourceBlock(lambda t: jnp.array([1.2 * jnp.sin(t), 0.6 * jnp.cos(t)]), name="pair"))
    blocks["sat_vec"] = builder.add(Saturate(limit=0.5, name="sat_vec"))
    builder.connect(pair.output_ports[0], blocks["sat_vec"].input_ports[0])
    integ = builder.add(Integrator(0.0, name="integ"))
    builder.connect(blocks["sat"].output_ports[0], integ.input_ports[0])
    cond = builder.add(SourceBlock(lambda t: t >= T_STOP, name="cond"))
    stop = builder.add(Stop(name="stop"))
    builder.connect(cond.output_ports[0], stop.input_ports[0])
    diagram = builder.build()
    recorded = {k: b.output_ports[0] for k, b in blocks.items()}
    recorded["integ"] = integ.output_ports[0]
    options = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    return jx.simulate(diagram, diagram.create_context(), (0.0, 10.0), options=options, recorded_signals=recorded)


def test_static_nonlinearities_match_numpy(run):
    t = run.time
    u = u_of(t)
    out = run.outputs
    np.testing.assert_allclose(out["sat"], np.clip(u, -0.5, 0.5), atol=1e-12)
    np.testing.assert_allclose(out["sat_soft"], soft_clip(u, -0.5, 0.5, 8.0), atol=1e-12)
    np.testing.assert_allclose(out["sat_dyn"], np.clip(u, -0.4, 0.3 + 0.1 * t), atol=1e-12)
    np.testing.assert_allclose(out["soft"], soft_clip(u, -0.5, 0.5, 20.0), atol=1e-12)
    np.testing.assert_allclose(out["dz"], np.where(np.abs(u) <= 0.5, 0.0, u), atol=1e-12)
    np.testing.assert_allclose(out["dz_shift"], np.where(np.abs(u) <= 0.5, 0.0, u - np.sign(u) * 0.5), atol=1e-12)
    np.testing.assert_allclose(out["dz_soft"], u - soft_clip(u, -0.5, 0.5, 30.0), atol=1e-12)
    np.testing.assert_allclose(out["dzi"], np.where(u > 0, u + 0.2, np.where(u < 0, u - 0.2, 0.0)), atol=1e-12)
    np.testing.assert_allclose(out["q"], 0.25 * np.round(u / 0.25), atol=1e-12)
    np.testing.assert_allclose(out["sat_vec"], np.clip(np.stack([u, 0.6 * np.cos(t)], 1), -0.5, 0.5), atol=1e-12)
    # The soft versions approach the hard ones as the sharpness grows.
    assert np.max(np.abs(soft_saturate(u, -0.5, 0.5, 1e4) - np.clip(u, -0.5, 0.5))) < 1e-4


def test_limit_crossings_are_located_and_stop_ends_the_run(run):
    t = run.time
    assert t[-1] == pytest.approx(T_STOP, abs=1e-9)
    a = np.arcsin(0.5 / 1.2)
    crossings = np.array([a, np.pi - a, np.pi + a])  # 2 pi - a is after the stop
    counts = run.stats.event_counts
    assert counts["sat.upper_limit"] == 2 and counts["sat.lower_limit"] == 1
    assert counts["dz.upper"] == 2 and counts["dz.lower"] == 1
    assert counts["stop.stop"] == 1
    jumps = t[1:][np.diff(t) == 0]
    for c in crossings:
        assert np.min(np.abs(jumps - c)) < 1e-9
    # An array input: each element crossing a limit flips the parity guard, so each is located too.
    b = np.arccos(0.5 / 0.6)
    vec_crossings = np.r_[crossings, b, np.pi - b, np.pi + b, 2 * np.pi - b]  # 0.6 cos t starts above 0.5
    vec_crossings = np.unique(vec_crossings[(vec_crossings > 0) & (vec_crossings < T_STOP)])
    assert counts["sat_vec.upper_limit"] + counts["sat_vec.lower_limit"] == len(vec_crossings)
    for c in vec_crossings:
        assert np.min(np.abs(jumps - c)) < 1e-9
    # Quantizer levels change where u crosses (k + 1/2) * 0.25.
    levels = (np.arange(-5, 5) + 0.5) * 0.25
    level_times = sorted(
        x for level in levels if abs(level) < 1.2
        for x in (np.arcsin(level / 1.2) % (2 * np.pi), (np.pi - np.arcsin(level / 1.2)) % (2 * np.pi))
        if x < T_STOP)
    assert counts["q.level"] == len(level_times)
    for c in level_times:
        assert np.min(np.abs(jumps - c)) < 1e-9
    # The integral of the clipped signal, with the kinks located, matches quadrature.
    exact, _ = scipy.integrate.quad(lambda s: np.clip(u_of(s), -0.5, 0.5), 0.0, T_STOP, points=crossings,
                                    epsabs=1e-13, limit=200)
    assert float(run.outputs["integ"][-1]) == pytest.approx(exact, abs=1e-8)


def test_rate_limiters_and_backlash_match_loops(run):
    ticks = np.arange(int(T_STOP / DT) + 1) * DT
    u = u_of(ticks)
    rl, srl, bl = [u[0]], [u[0]], [np.clip(0.0, u[0] - 0.2, u[0] + 0.2)]
    for k in range(1, len(u)):
        rl.append(rl[-1] + np.clip(u[k] - rl[-1], -0.2 * DT, 0.5 * DT))
        srl.append(srl[-1] + soft_clip(u[k] - srl[-1], -0.2 * DT, 0.5 * DT, 50.0))
        bl.append(np.clip(bl[-1], u[k] - 0.2, u[k] + 0.2))
    mid = np.searchsorted(run.time, ticks[:-1] + 0.5 * DT, side="right") - 1
    np.testing.assert_allclose(run.outputs["rl"][mid], rl[:-1], atol=1e-12)
    np.testing.assert_allclose(run.outputs["srl"][mid], srl[:-1], atol=1e-12)
    np.testing.assert_allclose(run.outputs["bl"][mid], bl[:-1], atol=1e-12)


def test_stop_already_true_at_the_start_ends_the_run_at_t0():
    builder = jx.DiagramBuilder()
    cond = builder.add(SourceBlock(lambda t: 1.0, name="cond"))
    stop = builder.add(Stop(name="stop"))
    integ = builder.add(Integrator(0.0, name="integ"))
    builder.connect(cond.output_ports[0], stop.input_ports[0])
    builder.connect(cond.output_ports[0], integ.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.5, 3.0))
    assert float(res.context.time) == pytest.approx(0.5)


def _grad_and_fd(f, x, eps=1e-6):
    grad = jax.grad(f)(x)
    fd = (f(x + eps) - f(x - eps)) / (2 * eps)
    return grad, fd


@pytest.mark.parametrize("x", [-0.7, -0.45, 0.1, 0.48, 0.9])
def test_soft_functions_gradients_match_finite_differences(x):
    for f in (lambda v: soft_saturate(v, -0.5, 0.5, 12.0), lambda v: soft_dead_zone(v, 0.5, 12.0),
              lambda v: soft_saturate(v, -jnp.inf, 0.5, 12.0)):
        grad, fd = _grad_and_fd(f, jnp.asarray(x))
        assert float(grad) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


def test_block_outputs_differentiate_in_inputs_and_parameters():
    sat = Saturate(upper_limit=0.5, lower_limit=-0.2, name="sat")
    ctx = sat.create_context()

    def out(u, upper):
        return _eval_with_input(sat, ctx.with_parameter("upper_limit", upper), u)

    # d clip(u, l, U) / du is 1 inside, 0 outside; / dU is 1 above the limit.
    assert float(jax.grad(out, argnums=0)(0.3, 0.5)) == 1.0
    assert float(jax.grad(out, argnums=0)(0.7, 0.5)) == 0.0
    assert float(jax.grad(out, argnums=1)(0.7, 0.5)) == 1.0
    soft = SoftSaturate(-0.5, 0.5, 10.0, name="soft")
    sctx = soft.create_context()
    grad = jax.grad(lambda s: _eval_with_input(soft, sctx.with_parameter("sharpness", s), 0.45))(10.0)
    fd = (_eval_with_input(soft, sctx.with_parameter("sharpness", 10.0 + 1e-6), 0.45)
          - _eval_with_input(soft, sctx.with_parameter("sharpness", 10.0 - 1e-6), 0.45)) / 2e-6
    assert float(grad) == pytest.approx(float(fd), rel=1e-6)


def _eval_with_input(block, ctx, u):
    """The block's output callback at input u (a traced value is fine)."""
    port = block.output_ports[0]
    return port.callback(ctx.time, ctx.state, u, **ctx.parameters)


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: Saturate(upper_limit=1.0, lower_limit=2.0, name="sat"),
         ["Saturate 'sat': lower_limit=2.0 is above upper_limit=1.0; swap them"]),
        (lambda: Saturate(limit=1.0, upper_limit=2.0, name="sat"), ["Saturate 'sat'", "limit=1.0", "upper_limit=2.0"]),
        (lambda: Saturate(limit=-1.0, name="sat"), ["Saturate 'sat'", "limit=-1.0", "negative"]),
        (lambda: Saturate(mode="smooth", name="sat"), ["Saturate 'sat'", "mode='smooth'", "'soft'"]),
        (lambda: SoftSaturate(1.0, 0.0, name="s"), ["SoftSaturate 's'", "lower_limit=1.0", "upper_limit=0.0"]),
        (lambda: SoftSaturate(sharpness=0.0, name="s"), ["SoftSaturate 's'", "sharpness=0.0"]),
        (lambda: DeadZone(-1.0, name="dz"), ["DeadZone 'dz'", "half_range=-1.0"]),
        (lambda: DeadZoneInverse(-1.0, name="dzi"), ["DeadZoneInverse 'dzi'", "half_range=-1.0"]),
        (lambda: Quantizer(0.0, name="q"), ["Quantizer 'q'", "interval=0.0", "positive"]),
        (lambda: Quantizer(0.1, mode="nearest", name="q"), ["Quantizer 'q'", "mode='nearest'", "'floor'"]),
        (lambda: RateLimiter(0.1, upper_limit=-1.0, name="rl"), ["RateLimiter 'rl'", "upper_limit=-1.0", ">= 0"]),
        (lambda: RateLimiter(0.1, lower_limit=1.0, name="rl"), ["RateLimiter 'rl'", "lower_limit=1.0", "<= 0"]),
        (lambda: RateLimiter(0.0, name="rl"), ["RateLimiter 'rl'", "dt=0.0"]),
        (lambda: Backlash(width=-0.1, name="bl"), ["Backlash 'bl'", "width=-0.1"]),
    ],
)
def test_validation_errors_name_block_parameter_and_value(build, words):
    with pytest.raises(ParameterError) as info:
        build()
    for word in words:
        assert word in str(info.value)
