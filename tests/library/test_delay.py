"""Transport delays against shifted references, a delay differential equation, shift registers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library.base import FeedthroughBlock, SourceBlock
from jaxonomy.library.delay import MaskedDelayBuffer, ShiftRegister, TransportDelay, VariableTransportDelay
from jaxonomy.library.integrators import Integrator


@pytest.fixture(scope="module")
def delays():
    builder = jx.DiagramBuilder()
    ramp = builder.add(SourceBlock(lambda t: 2.0 * t + 1.0, name="ramp"))
    sine = builder.add(SourceBlock(lambda t: jnp.sin(2.0 * t), name="sine"))
    pair = builder.add(SourceBlock(lambda t: jnp.array([t, -3.0 * t]), name="pair"))
    tau = builder.add(SourceBlock(lambda t: 0.3 + 0.1 * jnp.sin(t), name="tau"))
    blocks = {
        "ramp": TransportDelay(0.1, 0.35, initial_output=-1.0, name="ramp_delay"),
        "sine": TransportDelay(0.01, 0.5, name="sine_delay"),
        "pair": TransportDelay(0.1, 0.3, name="pair_delay"),
        "var": VariableTransportDelay(0.1, 1.0, initial_output=-1.0, name="var"),
        "var_zoh": VariableTransportDelay(0.1, 1.0, method="zero_order_hold", name="var_zoh"),
    }
    for blk in blocks.values():
        builder.add(blk)
    builder.connect(ramp.output_ports[0], blocks["ramp"].input_ports[0])
    builder.connect(sine.output_ports[0], blocks["sine"].input_ports[0])
    builder.connect(pair.output_ports[0], blocks["pair"].input_ports[0])
    for name in ("var", "var_zoh"):
        builder.connect(ramp.output_ports[0], blocks[name].input_ports[0])
        builder.connect(tau.output_ports[0], blocks[name].input_ports[1])
    integ = builder.add(Integrator(0.0, name="integ"))
    builder.connect(blocks["sine"].output_ports[0], integ.input_ports[0])
    diagram = builder.build()
    recorded = {k: b.output_ports[0] for k, b in blocks.items()}
    recorded["integ"] = integ.output_ports[0]
    # A step limit off the sample grid puts recorded rows between the samples.
    options = jx.SimulatorOptions(rtol=1e-10, atol=1e-12, max_minor_step_size=0.0137)
    return diagram, blocks, recorded, options


def test_transport_delay_matches_the_shifted_signal(delays):
    diagram, blocks, recorded, options = delays
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 3.0), options=options, recorded_signals=recorded)
    t, out = res.time, res.outputs
    assert np.any((np.abs(t / 0.1 - np.round(t / 0.1)) > 0.05))  # rows between samples
    # A ramp is delayed exactly by linear interpolation; before the delay the output is initial_output.
    late = t >= 0.35 + 1e-9
    np.testing.assert_allclose(out["ramp"][late], 2.0 * (t[late] - 0.35) + 1.0, atol=1e-12)
    np.testing.assert_array_equal(out["ramp"][t < 0.35 - 1e-9], -1.0)
    assert np.min(np.abs(t[1:][np.diff(t) == 0] - 0.35)) < 1e-9  # the switch is a located event
    # A smooth signal: interpolation error at most dt^2/8 max|u''| = 5e-5.
    shifted = np.where(t >= 0.5, np.sin(2.0 * (t - 0.5)), 0.0)
    err = np.abs(out["sine"] - shifted)
    assert err.max() < 5.1e-5
    exact_integral = (1.0 - np.cos(2.0 * (3.0 - 0.5))) / 2.0
    assert float(out["integ"][-1]) == pytest.approx(exact_integral, abs=2e-5)
    late = t >= 0.3 + 1e-9
    np.testing.assert_allclose(out["pair"][late], np.stack([t[late] - 0.3, -3.0 * (t[late] - 0.3)], 1), atol=1e-12)
    # Variable delay of a ramp: exact with linear read-out; the last sample at or before t - tau with ZOH.
    target = t - (0.3 + 0.1 * np.sin(t))
    late = target >= 1e-9
    np.testing.assert_allclose(out["var"][late], 2.0 * target[late] + 1.0, atol=1e-12)
    np.testing.assert_array_equal(out["var"][target < -1e-9], -1.0)
    away = late & (np.abs(target / 0.1 - np.round(target / 0.1)) > 1e-6)
    np.testing.assert_allclose(out["var_zoh"][away], 2.0 * 0.1 * np.floor(target[away] / 0.1) + 1.0, atol=1e-12)


def test_a_new_delay_value_reuses_the_program(delays):
    diagram, blocks, recorded, options = delays
    ctx = diagram.create_context().with_parameters({"ramp_delay.delay_seconds": 0.2})
    cached = len(diagram._plan_cache)
    res = jx.simulate(diagram, ctx, (0.0, 1.0), options=options, recorded_signals=recorded)
    assert len(diagram._plan_cache) == cached
    late = res.time >= 0.2 + 1e-9
    np.testing.assert_allclose(res.outputs["ramp"][late], 2.0 * (res.time[late] - 0.2) + 1.0, atol=1e-12)


def test_delay_closes_a_feedback_loop_delay_differential_equation():
    """x' = -x(t - 1) with x = 1 for t <= 0: x = 1 - t on [0, 1], 1 - t + (t - 1)^2 / 2 on [1, 2]."""
    builder = jx.DiagramBuilder()
    integ = builder.add(Integrator(1.0, name="integ"))
    delay = builder.add(TransportDelay(0.01, 1.0, initial_output=1.0, name="delay"))
    negate = builder.add(FeedthroughBlock(lambda u: -u, name="negate"))
    builder.connect(integ.output_ports[0], delay.input_ports[0])
    builder.connect(delay.output_ports[0], negate.input_ports[0])
    builder.connect(negate.output_ports[0], integ.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 2.0), recorded_signals={"x": integ.output_ports[0]},
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    t, x = res.time, res.outputs["x"]
    reference = np.where(t <= 1.0, 1.0 - t, 1.0 - t + 0.5 * (t - 1.0) ** 2)
    np.testing.assert_allclose(x, reference, atol=1e-8)


def test_delay_output_differentiates_in_the_delay():
    builder = jx.DiagramBuilder()
    ramp = builder.add(SourceBlock(lambda t: 2.0 * t * t, name="ramp"))
    delay = builder.add(TransportDelay(0.1, 0.35, name="delay"))
    builder.connect(ramp.output_ports[0], delay.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0))
    leaf = res.context[delay.system_id]
    params = dict(leaf.parameters)

    def readout(d):  # the output at t = 1 from the stored history, as a function of the delay
        params["delay_seconds"] = d
        return delay.output_ports[0].callback(jnp.asarray(1.0), leaf.state, None, **params)

    assert float(readout(0.35)) == pytest.approx(2.0 * 0.65**2, abs=0.01)
    grad = jax.grad(readout)(0.35)
    eps = 1e-6
    fd = (readout(0.35 + eps) - readout(0.35 - eps)) / (2 * eps)
    assert float(grad) == pytest.approx(float(fd), rel=1e-6)
    # t - delay = 0.65 lies between the samples 0.6 and 0.7, where the read-out is linear.
    assert float(grad) == pytest.approx(-(2 * 0.49 - 2 * 0.36) / 0.1, rel=1e-9)


def test_shift_register_and_masked_buffer():
    builder = jx.DiagramBuilder()
    ramp = builder.add(SourceBlock(lambda t: 10.0 * t, name="ramp"))
    reg = builder.add(ShiftRegister(3, initial_value=-1.0, dt=0.1, output="buffer", name="reg"))
    buf = builder.add(MaskedDelayBuffer(3, dt=0.1, output="buffer", name="buf"))
    builder.connect(ramp.output_ports[0], reg.input_ports[0])
    builder.connect(ramp.output_ports[0], buf.input_ports[0])
    diagram = builder.build()
    recorded = {"reg": reg.output_ports[0], "buf": buf.output_ports[0], "mask": buf.output_ports[1]}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 0.5), recorded_signals=recorded)
    at = lambda name, t: res.outputs[name][np.searchsorted(res.time, t, side="right") - 1]  # noqa: E731
    np.testing.assert_allclose(at("reg", 0.05), [0.0, -1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(at("reg", 0.15), [1.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(at("reg", 0.45), [4.0, 3.0, 2.0], atol=1e-12)
    np.testing.assert_array_equal(at("mask", 0.15), [True, True, False])
    np.testing.assert_allclose(at("buf", 0.15), [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(at("mask", 0.45), [True, True, True])


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: TransportDelay(0.1, 0.05, name="td"), ["TransportDelay 'td'", "delay_seconds=0.05", "dt=0.1"]),
        (lambda: TransportDelay(0.1, 1.0, history_length=5, name="td"),
         ["TransportDelay 'td'", "history_length=5", "at least 11"]),
        (lambda: TransportDelay(-0.1, 1.0, name="td"), ["TransportDelay 'td'", "dt=-0.1"]),
        (lambda: VariableTransportDelay(0.1, 0.0, name="v"), ["VariableTransportDelay 'v'", "max_delay_seconds=0.0"]),
        (lambda: VariableTransportDelay(0.1, 1.0, method="cubic", name="v"),
         ["VariableTransportDelay 'v'", "method='cubic'", "'linear'"]),
        (lambda: ShiftRegister(0, name="s"), ["ShiftRegister 's'", "n_steps=0"]),
        (lambda: ShiftRegister(3, signal_shape=(2,), initial_value=[1.0, 2.0, 3.0], name="s"),
         ["ShiftRegister 's'", "initial_value=[1.0, 2.0, 3.0]", "signal_shape=(2,)"]),
        (lambda: MaskedDelayBuffer(0, name="m"), ["MaskedDelayBuffer 'm'", "max_steps=0"]),
    ],
)
def test_validation_errors_name_block_parameter_and_value(build, words):
    with pytest.raises(ParameterError) as info:
        build()
    for word in words:
        assert word in str(info.value)
