"""`ReferenceSubdiagram`: a registered diagram factory, instantiated many times with its own parameters.

```python
def motor_stage(instance_name, parameters):
    builder = jx.DiagramBuilder()
    gain = builder.add(Gain(parameters["k"], name="gain"))
    builder.export_input(gain.input_ports[0])
    builder.export_output(gain.output_ports[0])
    return builder.build(name=instance_name, parameters=parameters)

ref = ReferenceSubdiagram.register(motor_stage, [Parameter(name="k", value=2.0)])
left = ReferenceSubdiagram.create_diagram(ref, "left")                               # k = 2.0
right = ReferenceSubdiagram.create_diagram(ref, "right", instance_parameters={"k": 5.0})
```

The interface is Jaxonomy 3.1's: `register(constructor, parameter_definitions=None,
ref_id=None) -> ref_id` (a new UUID string unless `ref_id` is given) and
`create_diagram(ref_id, instance_name, *args, instance_parameters=None, **kwargs)`, which calls
`constructor(*args, instance_name=instance_name, parameters={name: Parameter}, **kwargs)`.
Each instance gets its own `Parameter` objects (the definition's value, or the instance's),
so the instances are independent; they are the instance diagram's diagram-level parameters
(`jaxonomy.framework.diagram_parameters`), so a context of the enclosing diagram changes one
instance's value by path: `ctx.with_parameter("right.k", 7.0)`.

The registry is the class's, for the life of the process, as in 3.1: registering again under
the same `ref_id` replaces the factory.
"""

from __future__ import annotations

import uuid
from typing import Any, Callable

from ..framework.diagram import Diagram
from ..framework.errors import BuildError, ParameterError
from ..framework.parameters import Parameter

__all__ = ["ReferenceSubdiagram"]


class ReferenceSubdiagram:
    """Registered subdiagram factories (class methods only; see the module's documentation)."""

    _factories: dict[str, tuple[Callable[..., Diagram], dict[str, Parameter]]] = {}

    def __init__(self) -> None:
        raise TypeError("ReferenceSubdiagram is used through its class methods: register(...) and "
                        "create_diagram(ref_id, instance_name, ...)")

    @classmethod
    def register(cls, constructor: Callable[..., Diagram], parameter_definitions: list[Parameter] | None = None,
                 ref_id: str | None = None) -> str:
        """Register `constructor` with its parameters' definitions (named `Parameter`s with default
        values); returns the id to create instances with."""
        if not callable(constructor):
            raise BuildError(f"ReferenceSubdiagram.register: constructor must be callable, got "
                             f"{type(constructor).__name__}")
        definitions: dict[str, Parameter] = {}
        for definition in parameter_definitions or []:
            if not isinstance(definition, Parameter) or not isinstance(definition.name, str) or not definition.name:
                raise ParameterError(f"ReferenceSubdiagram.register: each parameter definition must be a named "
                                     f"Parameter (Parameter(name='k', value=1.0)), got {definition!r}")
            if definition.name in definitions:
                raise ParameterError(f"ReferenceSubdiagram.register: parameter '{definition.name}' is defined twice")
            definitions[definition.name] = definition
        if ref_id is not None and (not isinstance(ref_id, str) or not ref_id):
            raise BuildError(f"ReferenceSubdiagram.register: ref_id must be a non-empty string, got {ref_id!r}")
        ref_id = ref_id or str(uuid.uuid4())
        cls._factories[ref_id] = (constructor, definitions)
        return ref_id

    @classmethod
    def create_diagram(cls, ref_id: str, instance_name: str, *args: Any,
                       instance_parameters: dict[str, Any] | None = None, **kwargs: Any) -> Diagram:
        """A new instance: the registered constructor called with `instance_name`, the instance's
        parameters (definitions overridden by `instance_parameters`) and any further arguments."""
        if ref_id not in cls._factories:
            known = sorted(cls._factories)
            raise ParameterError(f"ReferenceSubdiagram with ref_id {ref_id} not found; registered ids: "
                                 f"{known or 'none'} (register the factory first)")
        constructor, definitions = cls._factories[ref_id]
        given = dict(instance_parameters or {})
        unknown = sorted(set(given) - set(definitions))
        if unknown:
            raise ParameterError(f"Parameter {unknown[0]} not found in parameter definitions of ReferenceSubdiagram "
                                 f"{ref_id}; defined: {sorted(definitions) or 'none'}")
        parameters = {name: Parameter(given[name] if name in given else definition.get(), name=name)
                      for name, definition in definitions.items()}
        diagram = constructor(*args, instance_name=instance_name, parameters=parameters, **kwargs)
        if not isinstance(diagram, Diagram):
            raise BuildError(f"ReferenceSubdiagram {ref_id}: the constructor returned {type(diagram).__name__}, "
                             "not a Diagram; return builder.build(name=instance_name, parameters=parameters)")
        if not diagram.parameters:  # the constructor built without them: they are still the instance's
            diagram.parameters = parameters
        diagram.ref_id = ref_id
        diagram.instance_parameters = given
        return diagram
