"""CustomJaxBlock and the function decorators against independent references."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jaxonomy as jx
from jaxonomy.framework.errors import BuildError, ParameterError, ShapeError
from jaxonomy.library import Constant, CustomJaxBlock, feedthrough_block, ode_block


class Signal(jx.LeafSystem):
    def __init__(self, f, **kwargs):
        super().__init__(**kwargs)
        self.declare_output_port(lambda t, s, **p: f(t), requires_inputs=False)


def run(block, source, t_end, **signals):
    builder = jx.DiagramBuilder()
    builder.add(source, block)
    builder.connect(source.output_ports[0], block.input_ports[0])
    diagram = builder.build()
    rec = {name: block.get_output_port(name) for name in signals.get("names", [])}
    return jx.simulate(diagram, diagram.create_context(), (0.0, t_end), recorded_signals=rec or None)


def test_discrete_statements_match_lfilter_and_keep_state():
    dt = 0.1
    block = CustomJaxBlock(dt=dt, inputs=["u"], outputs=["y", "n"], name="filt",
                           init_script="y = 0.0\nn = 0\ndef smooth(a, b):\n    return a * y_gain + b * (1 - y_gain)",
                           user_statements="y = smooth(y, u)\nn = n + 1",
                           finalize_script="mean_steps = n / 2",
                           static_parameters={"y_gain": 0.9})
    res = run(block, Signal(lambda t: jnp.sin(3 * t), name="s"), 2.05, names=["y", "n"])
    ticks = np.arange(21) * dt
    expected = scipy.signal.lfilter([0.1], [1.0, -0.9], np.sin(3 * ticks))
    t, y = res.time, res.outputs["y"]
    for k, tk in enumerate(ticks):
        inside = (t > tk + 1e-9) & (t < tk + dt - 1e-9)
        if inside.any():
            np.testing.assert_allclose(y[inside], expected[k], atol=1e-12)
    assert int(res.outputs["n"][-1]) == 21
    assert res.outputs["n"].dtype == np.int64
    assert float(block.finalize(res.context)["mean_steps"]) == 10.5


def test_outputs_dict_gives_the_value_before_the_first_step():
    block = CustomJaxBlock(dt=0.5, inputs=["u"], outputs={"v": ("float64", (2,))},
                           user_statements="v = jnp.array([u, 2 * u + time])", name="vec")
    res = run(block, Constant(3.0, name="c"), 1.2, names=["v"])
    np.testing.assert_allclose(res.outputs["v"][0], [0.0, 0.0])  # the row at t0 before the first step
    np.testing.assert_allclose(res.outputs["v"][-1], [3.0, 7.0])  # computed at t = 1.0


def test_agnostic_mode_is_a_feedthrough_function_with_dynamic_parameters():
    block = CustomJaxBlock(time_mode="agnostic", inputs=["u"], outputs=["y"], init_script="offset = 1.0",
                           user_statements="y = k * jnp.sin(u) + offset", dynamic_parameters={"k": 2.0})
    block.input_ports[0].fix_value(0.5)
    ctx = block.create_context()
    y = block.output_ports[0]
    assert float(y.eval(ctx)) == pytest.approx(2.0 * np.sin(0.5) + 1.0)
    assert float(y.eval(ctx.with_parameter("k", -1.0))) == pytest.approx(-np.sin(0.5) + 1.0)


def test_custom_block_errors():
    with pytest.raises(ParameterError, match=r"CustomJaxBlock 'c': user_statements line 2: invalid syntax"):
        CustomJaxBlock(dt=0.1, user_statements="y = 1\ny = = 2", name="c")
    with pytest.raises(ParameterError, match="time_mode='discrete' needs a positive dt"):
        CustomJaxBlock(outputs=["y"])
    with pytest.raises(ParameterError, match="accelerate_with_jax=False is not supported"):
        CustomJaxBlock(dt=0.1, accelerate_with_jax=False)
    with pytest.raises(ParameterError, match=r"never assign the output\(s\) \['z'\] \(strict=True\)"):
        CustomJaxBlock(dt=0.1, outputs=["y", "z"], user_statements="y = 1.0", strict=True)
    with pytest.raises(BuildError, match="init_script raised ZeroDivisionError"):
        CustomJaxBlock(dt=0.1, init_script="x = 1 / 0")
    block = CustomJaxBlock(dt=0.1, outputs=["n"], init_script="n = 0", user_statements="n = n + 0.5",
                           strict=True)
    with pytest.raises(ShapeError, match=r"changed 'n' from int64\[\] to float64\[\] \(strict=True\)"):
        jx.simulate(block, block.create_context(), (0.0, 1.0))


def test_ode_block_and_feedthrough_block():
    @ode_block(state_dim=2, num_inputs=1, name="spring")
    def spring(time, x, u, k=4.0):
        return jnp.array([x[1], -k * x[0] + u])

    @feedthrough_block
    def scale(u, gain=3.0):
        return gain * u

    assert spring.name == "spring" and set(spring.dynamic_parameters) == {"k"}
    builder = jx.DiagramBuilder()
    zero = builder.add(Constant(0.0, name="zero"))
    builder.add(spring, scale)
    builder.connect(zero.output_ports[0], spring.input_ports[0])
    builder.connect(spring.output_ports[0], scale.input_ports[0])
    diagram = builder.build()
    ctx = diagram.create_context()
    ctx = ctx.with_subcontext(spring.system_id, ctx[spring.system_id].with_continuous_state(jnp.array([1.0, 0.0])))
    res = jx.simulate(diagram, ctx, (0.0, 2.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"y": scale.output_ports[0]})
    t = res.time
    np.testing.assert_allclose(res.outputs["y"][:, 0], 3.0 * np.cos(2 * t), atol=1e-8)
