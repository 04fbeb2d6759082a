"""Example systems: classic ODE models with dynamic parameters.

They are library blocks (category "plants", `jaxonomy.library.plants`), listed
in the block catalog; this module keeps the `jaxonomy.models` names.

```python
import jaxonomy as jx
from jaxonomy.models import VanDerPol

vdp = VanDerPol(mu=2.0)
res = jx.simulate(vdp, vdp.create_context(), (0.0, 10.0), recorded_signals={"x": vdp.output_ports[0]})
```
"""

from __future__ import annotations

from ..library import plants as _plants
from ..library.plants import *  # noqa: F401,F403  (the names are the plants module's own list)

__all__ = list(_plants.__all__)
