"""The Python examples in jaxonomy.uq's module docstrings run."""

from __future__ import annotations

import importlib
import re

import pytest

MODULES = ["distributions", "sampling", "sobol", "batching"]


@pytest.mark.parametrize("name", MODULES)
def test_module_docstring_example_runs(name):
    module = importlib.import_module(f"jaxonomy.uq.{name}")
    (code,) = re.findall(r"```python\n(.*?)```", module.__doc__, flags=re.S)
    exec(compile(code, f"jaxonomy/uq/{name}.py", "exec"), {})  # the documentation's own example
