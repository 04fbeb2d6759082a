"""`Decay`: the smallest continuous system, xdot = -k x, for tests and examples.

```python
import numpy as np
import jaxonomy as jx

decay = jx.Decay(k=2.0, x0=3.0, name="decay")
res = jx.simulate(decay, decay.create_context(), (0.0, 1.0),
                  recorded_signals={"x": decay.output_ports[0]})
np.testing.assert_allclose(res.outputs["x"], 3.0 * np.exp(-2.0 * res.time), rtol=1e-5)
```
Its solution x(t) = x0 exp(-k (t - t0)) is known in closed form, and so is its
derivative in k, which makes it the reference problem for solvers and gradients.
"""

from __future__ import annotations

from typing import Any

from ..framework.leaf_system import LeafSystem

__all__ = ["Decay"]


class Decay(LeafSystem):
    """xdot = -k x with dynamic parameter `k` and initial state `x0`; output "x" = x.

    `x0` may be a scalar (a scalar state) or an array (one decay per element,
    all with rate `k`, which may be an array broadcasting with `x0`). `k` is
    dynamic: change it with `with_parameter` or in the context, differentiate
    or vmap over it, without recompiling.
    """

    def __init__(self, k: Any = 1.0, x0: Any = 1.0, name: str | None = None, **kwargs: Any):
        super().__init__(name=name, **kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_continuous_state(default_value=x0, ode=_rate, requires_inputs=False)
        self.declare_continuous_state_output(name="x")


def _rate(time, state, k):
    return -k * state.continuous_state
