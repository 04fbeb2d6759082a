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
See docs/acausal.md.
"""

from __future__ import annotations

from . import battery, electrical, hydraulic, rotational, thermal, translational
from .compiler import AcausalCompiler, SemiExplicitDAE
from .core import Component, EqnEnv
from .diagram import AcausalDiagram
from .errors import AcausalCompilerError, AcausalInitializationWarning, AcausalModelError
from .system import AcausalSystem

__all__ = [
    "AcausalCompiler", "AcausalSystem", "AcausalDiagram", "EqnEnv", "Component", "SemiExplicitDAE",
    "AcausalCompilerError", "AcausalModelError", "AcausalInitializationWarning", "electrical",
    "rotational", "translational", "thermal", "hydraulic", "battery",
]
