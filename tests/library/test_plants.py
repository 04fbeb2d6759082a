"""The plants as catalog blocks: metadata, ports, re-export by jaxonomy.models, layering.

Their dynamics are checked against SciPy in tests/models/test_examples.py.
"""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest

import jaxonomy.models as models
from jaxonomy.library import catalog, plants


@pytest.mark.parametrize("name", plants.__all__)
def test_plant_is_a_catalog_block_with_a_state_output(name):
    info = catalog("plants")[name]
    cls = getattr(plants, name)
    assert info.cls is cls is getattr(models, name)
    block = cls()
    assert block.output_ports and block.output_ports[0].name == info.outputs[0].name
    x0 = np.asarray(block.continuous_state_default)
    assert info.outputs[0].shape == f"({x0.size},)"
    for p in info.parameters:
        assert p.description
    eval(info.example, vars(plants))


@pytest.mark.parametrize("name, kwargs", [("Pendulum", {"input_port": True}), ("VanDerPol", {"input_port": True}),
                                          ("FitzHughNagumo", {"input_port": True}), ("CartPole", {}),
                                          ("PlanarQuadrotor", {}), ("Acrobot", {})])
def test_driven_plants_have_a_documented_input(name, kwargs):
    block = getattr(plants, name)(**kwargs)
    assert [p.name for p in block.input_ports] == ["u"]
    assert [p.name for p in catalog()[name].inputs] == ["u"]


def test_library_does_not_import_models():
    root = pathlib.Path(plants.__file__).parent
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                target = ("." * node.level) + (node.module or "")
                assert "models" not in target.split("."), f"{path.name} imports {target}"
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("jaxonomy.models") for a in node.names), path.name
