"""`Diagram` -> spec: a diagram built from library blocks, written back as a `ModelSpec`.

```python
spec = diagram_to_spec(diagram, stop_time=5.0)
assert diagram_to_spec(build_diagram(spec)) == spec
```
A block's parameters are read, in order of preference, from the JSON it was
built from (blocks made by `build_diagram`), the arguments it recorded at
construction (`_constructor_arguments`), or its dynamic and static parameters
of the same names as its constructor arguments. Values equal to the
constructor default are left out.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..framework.diagram import Diagram
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import get_block_info
from .build import ModelSpecError
from .spec import BlockSpec, ConnectionSpec, ModelSpec, PortExport, SolverSpec, SubsystemSpec

__all__ = ["diagram_to_spec", "block_to_spec", "to_json_value"]


def to_json_value(value: Any) -> Any:
    """Arrays, tuples and numpy scalars as plain JSON values (floats rounded-trip exactly)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value
    if isinstance(value, dict):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_value(v) for v in value]
    arr = np.asarray(value)
    if arr.dtype.kind == "b":
        return arr.tolist()
    if arr.dtype.kind in "iu":
        return arr.tolist()
    if arr.dtype.kind == "f":
        return arr.astype(float).tolist()
    if arr.dtype.kind in "OU" and arr.ndim > 0:
        return [to_json_value(v) for v in arr.tolist()]
    raise ModelSpecError(f"value {value!r} of type {type(value).__name__} cannot be written as JSON")


def _same(a: Any, b: Any) -> bool:
    try:
        if isinstance(a, (str, dict)) or isinstance(b, (str, dict)):
            return a == b
        if a is None or b is None:
            return a is b
        return np.shape(a) == np.shape(b) and bool(np.all(np.asarray(a) == np.asarray(b)))
    except (TypeError, ValueError):
        return False


def block_to_spec(leaf: LeafSystem, overrides: dict[str, Any] | None = None) -> BlockSpec:
    """The `BlockSpec` of one library block; `overrides` are dynamic-parameter values by name."""
    info = get_block_info(type(leaf))
    if info is None:
        raise ModelSpecError(
            f"block '{leaf.name}' is a {type(leaf).__name__}, which is not a library block with metadata; only "
            "catalog blocks can be written to a model spec"
        )
    overrides = overrides or {}
    recorded = getattr(leaf, "_spec_parameters", None)
    if recorded is not None and not overrides:
        return BlockSpec(type=info.name, name=leaf.name, parameters=dict(recorded))
    args = getattr(leaf, "_constructor_arguments", None)
    params: dict[str, Any] = {}
    for p in info.parameters:
        if args is not None and p.name in args:
            value = args[p.name]
        elif p.name in leaf._dynamic_parameters:
            value = leaf._dynamic_parameters[p.name]
        elif p.name in leaf._static_parameters:
            value = leaf._static_parameters[p.name]
        elif recorded is not None and p.name in recorded:
            value = recorded[p.name]
        else:
            continue
        if p.name in overrides:
            value = overrides[p.name]
        if isinstance(value, dict):
            value = {k: overrides.get(k, v) for k, v in value.items()}
        if not p.required and _same(value, p.default):
            continue
        params[p.name] = to_json_value(value)
    return BlockSpec(type=info.name, name=leaf.name, parameters=params)


def _scope(diagram: Diagram, overrides: dict[str, Any], prefix: str = "") -> dict:
    blocks, subsystems = [], []
    for node in diagram.nodes:
        if isinstance(node, Diagram):
            subsystems.append(SubsystemSpec(**_scope(node, overrides, f"{prefix}{node.name}.")))
        else:
            own = {path[len(prefix) + len(node.name) + 1:]: v for path, v in overrides.items()
                   if path.startswith(f"{prefix}{node.name}.") and "." not in path[len(prefix) + len(node.name) + 1:]}
            blocks.append(block_to_spec(node, own))
    connections = []
    for (dst, dst_index), (src, src_index) in diagram.connection_map.items():
        connections.append(ConnectionSpec(source=f"{src.name}.{src.output_ports[src_index].name}",
                                          target=f"{dst.name}.{dst.input_ports[dst_index].name}"))
    inputs = []
    for name, targets in diagram.exported_inputs:
        for target in targets:
            inputs.append(PortExport(name=name, port=f"{target.system.name}.{target.name}"))
    outputs = [PortExport(name=name, port=f"{inner.system.name}.{inner.name}")
               for name, inner in diagram.exported_outputs]
    return dict(name=diagram.name, blocks=blocks, subsystems=subsystems, connections=connections,
                inputs=inputs, outputs=outputs)


def diagram_to_spec(diagram: Diagram, name: str | None = None, description: str | None = None,
                    stop_time: float = 10.0, solver: SolverSpec | None = None) -> ModelSpec:
    """The `ModelSpec` of `diagram` (parameter values set with `with_parameters` included)."""
    if not isinstance(diagram, Diagram):
        raise ModelSpecError(f"diagram_to_spec takes a Diagram, got {type(diagram).__name__}; wrap a single "
                             "block in a DiagramBuilder first")
    scope = _scope(diagram, dict(diagram._parameter_overrides))
    scope["name"] = name or diagram.name
    return ModelSpec(**scope, description=description, stop_time=stop_time, solver=solver or SolverSpec())
