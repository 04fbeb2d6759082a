"""`@ports`: declare a block's input and output ports on the class.

```python
import jax.numpy as jnp
import jaxonomy as jx

@jx.ports(inputs=["u"], outputs=["y"])
class SisoBlock(jx.LeafSystem):
    '''One input 'u' and one output 'y'; subclasses give 'y' its callback.'''

class Gain(SisoBlock):
    def __init__(self, k=2.0, **kwargs):
        super().__init__(**kwargs)  # SisoBlock's __init__ has run: 'u' and 'y' exist
        self.declare_dynamic_parameter("k", k)
        self.configure_output_port(0, lambda t, state, u, k: k * u)

g = Gain(name="g")
assert [p.name for p in g.input_ports] == ["u"] and g.output_ports[0].name == "y"
g.input_ports[0].fix_value(3.0)
assert float(g.output_ports[0].eval(g.create_context())) == 6.0

@jx.ports(inputs=2, outputs=1)  # in_0, in_1 and out_0
class Sum2(jx.LeafSystem):
    pass

s = Sum2(name="s")
s.configure_output_port(0, lambda t, state, a, b: a + b)
```
"""

from __future__ import annotations

import functools
from typing import Callable, Sequence

from .errors import BuildError
from .leaf_system import LeafSystem

__all__ = ["ports"]


def _port_names(cls: type, kind: str, spec: Sequence[str] | int) -> list[str | None]:
    """Names to declare; None for an int count, so the block numbers them (`in_k`, `out_k`)."""
    if isinstance(spec, bool) or not isinstance(spec, (int, list, tuple)):
        raise BuildError(f"@ports on {cls.__name__}: {kind} must be a list of names or a count, got {spec!r}")
    if isinstance(spec, int):
        if spec < 0:
            raise BuildError(f"@ports on {cls.__name__}: {kind}={spec} must be a count >= 0")
        return [None] * spec
    for name in spec:
        if not isinstance(name, str) or not name:
            raise BuildError(f"@ports on {cls.__name__}: {kind[:-1]} names must be non-empty strings, got {name!r}")
    return list(spec)


def ports(inputs: Sequence[str] | int = (), outputs: Sequence[str] | int = ()) -> Callable[[type], type]:
    """Class decorator for `LeafSystem` subclasses: declare ports after `__init__` runs.

    `inputs` and `outputs` are lists of port names, or counts (`inputs=2`
    declares `in_0` and `in_1`, numbered after any inputs the body declared).
    The ports are declared when the decorated class's `__init__` returns, so
    that body cannot refer to them; a subclass calling `super().__init__()`,
    or the code that builds the block, can. Outputs get no callback: give each
    one with `configure_output_port(index, callback, ...)`. Evaluating an
    output that still has none raises `BuildError` naming the block and port,
    and `validate_diagram` reports it before a simulation.

    Raises `TypeError` when applied to something that is not a `LeafSystem`
    subclass, and `BuildError` for a bad count, a bad name, or a name used
    twice (also when instantiating, if the body declared a port of that name).
    """

    def decorate(cls: type) -> type:
        if not (isinstance(cls, type) and issubclass(cls, LeafSystem)):
            raise TypeError(f"@ports decorates LeafSystem subclasses, not {cls!r}")
        input_names = _port_names(cls, "inputs", inputs)
        output_names = _port_names(cls, "outputs", outputs)
        named = [n for n in input_names + output_names if n is not None]
        repeated = sorted({n for n in named if named.count(n) > 1})
        if repeated:
            raise BuildError(f"@ports on {cls.__name__}: port names {repeated} are used more than once; "
                             "input and output names share one namespace")
        original_init = cls.__init__

        @functools.wraps(original_init)
        def __init__(self, *args, **kwargs):
            original_init(self, *args, **kwargs)
            for name in input_names:
                self.declare_input_port(name=name)
            for name in output_names:
                self.declare_output_port(None, name=name)

        cls.__init__ = __init__
        return cls

    return decorate
