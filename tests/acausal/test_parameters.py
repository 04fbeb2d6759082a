"""Component parameters are ordinary dynamic parameters: no retrace on a new value,
gradients that match finite differences, batch sweeps."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, EqnEnv
from jaxonomy.acausal import electrical as elec

from .helpers import series_loop


def _rc_block(R=1.0, C=0.5):
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, r = elec.VoltageSource(ev, name="vs", v=1.0), elec.Resistor(ev, name="r1", R=R)
    c = elec.Capacitor(ev, name="c1", C=C, initial_voltage=0.0, initial_voltage_fixed=True)
    g, vm = elec.Ground(ev, name="g"), elec.VoltageSensor(ev, name="vm")
    series_loop(ad, vs, [r, c], g, vm)
    return AcausalCompiler(ev, ad)(name="rc"), c


def test_new_parameter_value_does_not_retrace():
    block, _ = _rc_block()
    model = block._model
    calls = []
    original = model.fn

    def counting(*args):
        calls.append(1)
        return original(*args)

    model.fn = counting
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    ctx = block.create_context()
    first = jx.simulate(block, ctx, (0.0, 1.0), options=opts)
    traced = len(calls)
    assert traced > 0
    second = jx.simulate(block, ctx.with_parameter("r1_R", 2.0), (0.0, 1.0), options=opts)
    assert len(calls) == traced  # the compiled program was reused
    v1 = float(first.context.continuous_state[0])
    v2 = float(second.context.continuous_state[0])
    assert v1 == pytest.approx(1 - np.exp(-1.0 / 0.5), abs=1e-8)
    assert v2 == pytest.approx(1 - np.exp(-1.0 / 1.0), abs=1e-8)


@pytest.mark.slow  # reverse mode through the solver: about 35 s to compile on the shared 2-core machine
def test_gradient_wrt_capacitance_matches_finite_differences():
    block, _ = _rc_block()
    opts = jx.SimulatorOptions(enable_autodiff=True, rtol=1e-10, atol=1e-12)

    def final_voltage(C):
        ctx = block.create_context()
        ctx.parameters["c1_C"] = C
        return jx.simulate(block, ctx, (0.0, 1.0), options=opts).context.continuous_state[0]

    grad = float(jax.grad(final_voltage)(0.5))
    eps = 1e-5
    fd = (float(final_voltage(0.5 + eps)) - float(final_voltage(0.5 - eps))) / (2 * eps)
    analytic = -np.exp(-1.0 / 0.5) / 0.5 ** 2  # d/dC (1 - exp(-t/(RC))) at t = R = 1
    assert grad == pytest.approx(fd, rel=1e-6)
    assert grad == pytest.approx(analytic, rel=1e-6)


def test_simulate_batch_sweeps_a_component_parameter():
    block, _ = _rc_block()
    builder = jx.DiagramBuilder()
    b = builder.add(block)
    diagram = builder.build()
    R = np.array([0.5, 1.0, 2.0])
    res = jx.simulate_batch(diagram, (0.0, 1.0), param_batches={"rc.r1_R": R},
                            recorded_signals={"v": b.get_output_port("vm_v")},
                            options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    final = np.asarray(res.outputs["v"])[:, -1]
    np.testing.assert_allclose(final, 1 - np.exp(-1.0 / (R * 0.5)), atol=1e-7)
