"""BatteryCell against the closed-form solution for a constant current."""

from __future__ import annotations

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import BatteryCell, Constant

P = dict(E0=3.366, K=0.0076, Q=2.3, R=0.01, tau=30.0, A=0.26422, B=26.5487)


def shepherd(t, i, soc0):
    """Closed form: it(t) = it0 + i t / 3600, i*(t) = i (1 - exp(-t / tau))."""
    E0, K, Q, R, tau, A, B = (P[k] for k in ("E0", "K", "Q", "R", "tau", "A", "B"))
    it = (1 - soc0) * Q + i * t / 3600.0
    i_star = i * (1 - np.exp(-t / tau))
    pol = np.where(i_star >= 0, K * Q / (Q - it), K * Q / (it + 0.1 * Q)) * i_star
    return E0 - R * i - pol - K * Q / (Q - it) * it + A * np.exp(-B * it), 1 - it / Q


@pytest.mark.parametrize("current", [2.3, -1.0])
def test_battery_cell_constant_current(current):
    builder = jx.DiagramBuilder()
    i = builder.add(Constant(current, name="i"))
    cell = builder.add(BatteryCell(initial_SOC=0.8, name="cell"))
    builder.connect(i.output_ports[0], cell.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 600.0),
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"v": cell.output_ports[0], "soc": cell.output_ports[1]})
    v_ref, soc_ref = shepherd(res.time, current, 0.8)
    np.testing.assert_allclose(res.outputs["v"], v_ref, atol=1e-9)
    np.testing.assert_allclose(res.outputs["soc"], soc_ref, atol=1e-12)
    assert res.outputs["soc"][-1] == pytest.approx(0.8 - current * 600 / 3600 / 2.3, abs=1e-12)


def test_battery_cell_rejects_bad_parameters():
    with pytest.raises(ParameterError, match=r"BatteryCell 'b': initial_SOC=1.5 must be in \[0, 1\]"):
        BatteryCell(initial_SOC=1.5, name="b")
    with pytest.raises(ParameterError, match="Q=0 must be positive"):
        BatteryCell(Q=0)


def test_battery_voltage_gradient_matches_finite_differences():
    import jax

    cell = BatteryCell(initial_SOC=0.9, name="cell")
    cell.input_ports[0].fix_value(1.5)
    opts = jx.SimulatorOptions(enable_autodiff=True, rtol=1e-10, atol=1e-12)

    def final_voltage(theta):
        ctx = cell.create_context()
        ctx.parameters["R"], ctx.parameters["tau"] = theta[0], theta[1]
        res = jx.simulate(cell, ctx, (0.0, 60.0), options=opts)
        return cell.output_ports[0].eval(res.context)

    theta = jax.numpy.array([0.01, 30.0])
    grad = jax.grad(final_voltage)(theta)
    for k, h in ((0, 1e-5), (1, 1e-3)):
        e = np.zeros(2)
        e[k] = h
        fd = (final_voltage(theta + e) - final_voltage(theta - e)) / (2 * h)
        assert float(grad[k]) == pytest.approx(float(fd), rel=1e-5)
