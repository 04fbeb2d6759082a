"""SKILL.md's Python example runs; server.json describes this package truthfully."""

from __future__ import annotations

import json
import re

import numpy as np

import jaxonomy

from .conftest import ROOT


def test_skill_python_example_runs():
    text = (ROOT / "SKILL.md").read_text()
    [code] = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    namespace: dict = {}
    exec(compile(code, "SKILL.md", "exec"), namespace)  # the documentation's own example, not user input
    res, lin = namespace["res"], namespace["lin"]
    assert abs(float(np.asarray(res.outputs["y"])[-1]) - 1.0) < 0.01
    # Opened at the plant's input: every state (PID and plant), the plant's poles among the eigenvalues.
    assert lin.A.shape == (4, 4) and lin.B.shape == (4, 1)
    poles = np.roots([1.0, 0.5, 2.0])
    assert all(np.min(np.abs(lin.eigenvalues() - p)) < 1e-9 for p in poles)


def test_server_json_matches_the_package():
    server = json.loads((ROOT / "server.json").read_text())
    assert server["name"] == "io.github.machinavitalis/jaxonomy"
    assert server["version"] == jaxonomy.__version__
    assert len(server["description"]) <= 100
    [package] = server["packages"]
    assert package["registryType"] == "pypi" and package["identifier"] == "jaxonomy"
    assert package["version"] == jaxonomy.__version__ and package["transport"] == {"type": "stdio"}
    assert [a["value"] for a in package["packageArguments"]] == ["mcp"]  # `jaxonomy mcp` starts the server
    assert "io.github.machinavitalis/jaxonomy" in (ROOT / "docs" / "mcp.md").read_text()
