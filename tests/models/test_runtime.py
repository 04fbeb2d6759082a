"""jaxonomy.models.runtime: a value change (parameters, defaults set for the first time, initial states,
stop time, sweep values and sizes) reuses the compiled program and gives the fresh build's answer; a
structure change compiles."""

from __future__ import annotations

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.models.runtime import CompiledModel, ModelCache, structure_key
from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec

FIRST_ORDER = {"states": ["y"], "equations": ["(K*u - y)/tau"], "inputs": ["u"], "parameters": {"K": 1.0, "tau": 1.0}}


def _plant(**changes) -> ModelSpec:
    plant = {**FIRST_ORDER, **changes}
    return ModelSpec(name="fo", blocks=[
        BlockSpec(type="Step", name="u", parameters={"step_time": 0.5}),
        BlockSpec(type="ExpressionODE", name="plant", parameters=plant),
        BlockSpec(type="DeadZone", name="g", parameters={}),
    ], connections=[ConnectionSpec(source="u.0", target="plant.u"), ConnectionSpec(source="plant.0", target="g.0")])


def _pendulum(x0) -> ModelSpec:
    return ModelSpec(name="p", blocks=[BlockSpec(type="Pendulum", name="p", parameters={"x0": x0, "d": 0.2})])


OPTIONS = jx.SimulatorOptions(max_minor_step_size=0.05, rtol=1e-9, atol=1e-11)


def _run(model: CompiledModel, spec: ModelSpec, signal: str, stop: float = 6.0):
    run = model.simulate(model.context_for(spec), stop, model.ports([signal]), OPTIONS)
    return run, run.outputs[signal]


@pytest.mark.parametrize("base, changed, signal", [
    (_plant(), _plant(initial_state=[0.7]), "g.out_0"),                             # ExpressionODE initial_state
    (_plant(), _plant(parameters={"K": 2.0, "tau": 0.5}), "g.out_0"),               # dynamic parameters
    (_pendulum([0.5, 0.0]), _pendulum([1.2, -0.3]), "p.out_0"),                      # a plant's x0
])
def test_values_reuse_the_program_and_match_a_fresh_build(base, changed, signal):
    model = CompiledModel(base)
    assert structure_key(base) == structure_key(changed)
    first, _ = _run(model, base, signal)
    assert first.compiled
    again, y = _run(model, changed, signal)
    assert not again.compiled
    fresh = CompiledModel(changed)
    _, y_fresh = _run(fresh, changed, signal)
    np.testing.assert_allclose(y, y_fresh, rtol=1e-12, atol=1e-12)


def test_a_parameter_left_at_its_default_set_later_is_a_value():
    base = _plant()
    changed = base.model_copy(deep=True)
    changed.blocks[2].parameters["half_range"] = 0.2  # DeadZone's half_range was at its default (1.0)
    assert structure_key(base) == structure_key(changed)
    model = CompiledModel(base)
    _, y1 = _run(model, base, "g.out_0")
    again, y2 = _run(model, changed, "g.out_0")
    assert not again.compiled
    _, y_fresh = _run(CompiledModel(changed), changed, "g.out_0")
    np.testing.assert_allclose(y2, y_fresh, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(y2)) > 0.5 and np.max(np.abs(y1)) < 1e-9  # 1 - 0.2 above, nothing through +-1


def test_initial_state_against_the_analytic_response():
    spec = _plant(initial_state=[0.7], parameters={"K": 2.0, "tau": 0.5})
    model = CompiledModel(_plant())
    run = model.simulate(model.context_for(spec), 3.0, model.ports(["plant.out_0"]), OPTIONS)
    t, y = run.time, run.outputs["plant.out_0"][:, 0]
    y05 = 0.7 * np.exp(-0.5 / 0.5)
    exact = np.where(t <= 0.5, 0.7 * np.exp(-t / 0.5), 2.0 + (y05 - 2.0) * np.exp(-(t - 0.5) / 0.5))
    np.testing.assert_allclose(y, exact, atol=1e-7)


def test_structure_changes_have_another_key():
    base = _plant()
    assert structure_key(base) != structure_key(_plant(equations=["(K*u - y)/tau + 0"]))
    assert structure_key(base) != structure_key(_plant(initial_state=[0.0, 1.0], states=["y", "z"],
                                                        equations=["(K*u - y)/tau", "y"]))
    cache = ModelCache(size=2)
    m1, hit1 = cache.get(base)
    m2, hit2 = cache.get(_plant(initial_state=[0.3]))
    assert m1 is m2 and not hit1 and hit2 and cache.builds == 1
    with pytest.raises(jx.ParameterError if hasattr(jx, "ParameterError") else Exception, match="structure"):
        m1.context_for(_plant(equations=["u - y"]))


def test_sweeps_of_other_sizes_share_one_program_and_match_single_runs():
    spec = _plant()
    model = CompiledModel(spec)
    context = model.context_for(spec)
    ports = model.ports(["plant.out_0"])
    t, out5 = model.sweep(context, "plant.tau", [0.5, 1.0, 1.5, 2.0, 2.5], 5.0, ports, OPTIONS)
    before = model.compile_count()
    t7, out7 = model.sweep(context, "plant.tau", [0.4, 0.8, 1.2, 1.6, 2.0, 2.4, 2.8], 5.0, ports, OPTIONS)
    assert model.compile_count() == before
    assert out5["plant.out_0"].shape[0] == 5 and out7["plant.out_0"].shape[0] == 7
    for k, tau in enumerate([0.4, 0.8, 1.2, 1.6, 2.0, 2.4, 2.8]):
        exact = np.where(t7 > 0.5, 1.0 - np.exp(-(t7 - 0.5) / tau), 0.0)
        # Linear interpolation onto the grid from steps of at most 0.05: error <= h**2/8 * max|y''| = 2e-3.
        np.testing.assert_allclose(out7["plant.out_0"][k][:, 0], exact, atol=0.05**2 / 8 / min(tau, 2.8)**2)
