"""The top-level names of the public contract (API.md §1.1) exist, are in
`__all__`, and are the objects they say they are."""

from __future__ import annotations

import inspect

import pytest

import jaxonomy as jx

CONTRACT = """
LeafSystem DiagramBuilder Parameter parameters ports submodel_function validate_diagram StateMachineBuilder
backend set_backend
linearize LinearizedSystem discretize with_observer trajopt
simulate simulate_batch simulate_distributed simulate_jacfwd scalar_cost_simulate simulate_static_sweep
simulate_with_event_time_grad Simulator SimulatorOptions BatchSimulationResults estimate_max_major_steps
ODESolver ODESolverOptions Decay
event_time_gradient event_time_jacobian event_times_gradient multi_event_time_gradient
vmap_event_time_gradient vmap_event_times_gradient
load_model load_model_from_dir
precision_info assert_float64_active PrecisionInfo precision_policy active_precision_policy
enable_persistent_jit_cache
""".split()


@pytest.mark.parametrize("name", CONTRACT)
def test_contract_name_is_exported(name):
    assert name in jx.__all__
    obj = getattr(jx, name)
    assert obj is not None
    if name[0].isupper() and name not in ("PrecisionInfo",):
        assert inspect.isclass(obj), name


def test_every_name_in_all_resolves():
    assert [n for n in jx.__all__ if not hasattr(jx, n)] == []


def test_backend_is_the_proxy_not_the_module():
    assert jx.backend.name == "jax"
    assert float(jx.backend.cos(0.0)) == 1.0


@pytest.mark.parametrize("name", ["acausal", "uq"])
def test_subpackages_load_on_first_use(name):
    assert getattr(jx, name).__name__ == f"jaxonomy.{name}"
