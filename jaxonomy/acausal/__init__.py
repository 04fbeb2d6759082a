"""Acausal (equation-based) multi-domain modelling.

```python
from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, EqnEnv
from jaxonomy.acausal import electrical as elec
ev = EqnEnv()
ad = AcausalDiagram()
vs, r = elec.VoltageSource(ev, name="vs", v=1.0), elec.Resistor(ev, name="r", R=1.0)
c, gnd = elec.Capacitor(ev, name="c", C=1.0), elec.Ground(ev, name="gnd")
ad.connect(vs, "p", r, "n"); ad.connect(r, "p", c, "p"); ad.connect(c, "n", vs, "n"); ad.connect(vs, "n", gnd, "p")
block = AcausalCompiler(ev, ad)(name="rc")
```
Names load on first use, so that the library catalog can register `AcausalModel`
without importing sympy. See docs/acausal.md.
"""

from __future__ import annotations

import importlib

from .errors import AcausalCompilerError, AcausalInitializationWarning, AcausalModelError

_DOMAINS = ("electrical", "rotational", "translational", "thermal", "fluid", "fluid_media", "hydraulic", "battery",
            "component_library")
_NAMES = {
    "AcausalCompiler": "compiler",
    "SemiExplicitDAE": "compiler",
    "AcausalSystem": "system",
    "AcausalDiagram": "diagram",
    "EqnEnv": "core",
    "Component": "core",
    "AcausalModel": "spec",
    "component_types": "spec",
    "describe_component": "spec",
    "NeuralDAEBlock": "neural",
    "add_neural_correction": "neural",
}

__all__ = [
    "AcausalCompiler", "AcausalSystem", "AcausalDiagram", "EqnEnv", "Component", "SemiExplicitDAE",
    "AcausalCompilerError", "AcausalModelError", "AcausalInitializationWarning", "AcausalModel",
    "component_types", "describe_component", "NeuralDAEBlock", "add_neural_correction", *_DOMAINS,
]


def __getattr__(name: str):
    if name in _DOMAINS:
        return importlib.import_module(f"{__name__}.{name}")
    if name in _NAMES:
        return getattr(importlib.import_module(f"{__name__}.{_NAMES[name]}"), name)
    raise AttributeError(f"module 'jaxonomy.acausal' has no attribute {name!r}")
