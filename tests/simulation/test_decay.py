"""`Decay` against its closed-form solution x0 exp(-k t)."""

from __future__ import annotations

import re

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.simulation import decay as decay_module
from jaxonomy.simulation.decay import Decay


def test_docstring_example_runs():
    (code,) = re.findall(r"```python\n(.*?)```", decay_module.__doc__, flags=re.S)
    namespace = type("jx", (), {"Decay": Decay, "simulate": staticmethod(jx.simulate)})
    exec(code.replace("import jaxonomy as jx\n", ""), {"jx": namespace})


def test_structure_and_defaults():
    d = Decay()
    assert [p.name for p in d.output_ports] == ["x"] and d.input_ports == []
    assert float(d.get_parameter("k")) == 1.0
    ctx = d.create_context()
    assert float(ctx.continuous_state) == 1.0 and jnp.shape(ctx.continuous_state) == ()
    assert d.name == "Decay" and Decay(name="dec").name == "dec"


@pytest.mark.parametrize("k, x0", [(1.0, 1.0), (0.5, 2.0), (3.0, -1.5)])
def test_simulate_matches_exponential(k, x0):
    d = Decay(k=k, x0=x0)
    res = jx.simulate(d, d.create_context(), (0.0, 2.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"x": d.output_ports[0]})
    t = np.asarray(res.time)
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(res.outputs["x"], x0 * np.exp(-k * t), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(res.context.continuous_state, x0 * np.exp(-2.0 * k), rtol=1e-8)


def test_vector_state_and_changed_parameter_in_a_diagram():
    builder = jx.DiagramBuilder()
    d = builder.add(Decay(k=jnp.array([1.0, 2.0]), x0=jnp.array([1.0, 4.0]), name="d"))
    diagram = builder.build()
    ctx = diagram.create_context().with_parameter("d.k", jnp.array([0.25, 0.5]))
    res = jx.simulate(diagram, ctx, (0.0, 1.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    np.testing.assert_allclose(res.context[d.system_id].continuous_state,
                               np.array([1.0, 4.0]) * np.exp(-np.array([0.25, 0.5])), rtol=1e-8)

