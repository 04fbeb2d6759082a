"""Step-by-step edits of a `ModelSpec`: each returns a new spec and never changes its input.

```python
spec, block = add_block(spec, "Gain", "k", {"gain": 2.0})
spec, _ = connect(spec, "src.out_0", "k.0")
```
Every edit is checked as it is made (the block type exists, its parameters
build, ports exist and a target is free) and raises `ModelSpecError` naming
the fix; the caller keeps the old spec on error.
"""

from __future__ import annotations

import difflib
from typing import Any

from ..framework.leaf_system import LeafSystem
from .build import ModelSpecError, block_type, make_block, resolve_port
from .spec import BlockSpec, ConnectionSpec, ModelSpec, SubsystemSpec, split_port_ref

__all__ = ["add_block", "remove_block", "set_parameters", "connect", "disconnect", "find_block_spec",
           "block_ports", "scope_system"]


def _unknown_block(scope: SubsystemSpec, name: str) -> ModelSpecError:
    names = scope.names()
    close = difflib.get_close_matches(name, names, n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return ModelSpecError(
        f"model '{scope.name}' has no block named '{name}'{hint}; its blocks are {', '.join(names) or 'none yet'}"
    )


def find_block_spec(spec: ModelSpec, path: str) -> tuple[list[str], BlockSpec]:
    """(subsystem names, block spec) of the block at `path` ("block" or "sub.block")."""
    parts = path.split(".")
    scope: SubsystemSpec = spec
    for part in parts[:-1]:
        sub = scope.subsystem(part)
        if sub is None:
            raise _unknown_block(scope, part)
        scope = sub
    block = scope.block(parts[-1])
    if block is None:
        raise _unknown_block(scope, parts[-1])
    return parts[:-1], block


def _replace_block(spec: ModelSpec, scopes: list[str], new: BlockSpec) -> ModelSpec:
    def rebuild(scope: SubsystemSpec, rest: list[str]) -> SubsystemSpec:
        if not rest:
            blocks = [new if b.name == new.name else b for b in scope.blocks]
            return scope.model_copy(update={"blocks": blocks})
        subs = [rebuild(s, rest[1:]) if s.name == rest[0] else s for s in scope.subsystems]
        return scope.model_copy(update={"subsystems": subs})

    return rebuild(spec, scopes)


def block_ports(block: LeafSystem) -> dict[str, list[str]]:
    return {"inputs": [p.name for p in block.input_ports], "outputs": [p.name for p in block.output_ports]}


def add_block(spec: ModelSpec, type_name: str, name: str, parameters: dict[str, Any] | None = None,
              max_blocks: int | None = None) -> tuple[ModelSpec, LeafSystem]:
    """Add a block to the root scope; returns the new spec and the built block (for its ports)."""
    info = block_type(type_name)
    if max_blocks is not None and spec.count_blocks() >= max_blocks:
        raise ModelSpecError(f"model '{spec.name}' already has {max_blocks} blocks, the limit; remove blocks or "
                             "split the model")
    if name in spec.names():
        raise ModelSpecError(f"model '{spec.name}' already has a block named '{name}'; choose another name or "
                             f"remove_block('{name}') first")
    try:
        block_spec = BlockSpec(type=info.name, name=name, parameters=dict(parameters or {}))
    except ValueError as exc:
        raise ModelSpecError(_first_error(exc)) from None
    block = make_block(block_spec, spec.parameters)
    return spec.model_copy(update={"blocks": [*spec.blocks, block_spec]}), block


def remove_block(spec: ModelSpec, name: str) -> tuple[ModelSpec, list[ConnectionSpec]]:
    """Remove a root-scope block and every connection and export touching it."""
    if spec.block(name) is None and spec.subsystem(name) is None:
        raise _unknown_block(spec, name)

    def touches(ref: str) -> bool:
        return split_port_ref(ref)[0] == name

    removed = [c for c in spec.connections if touches(c.source) or touches(c.target)]
    update = {
        "blocks": [b for b in spec.blocks if b.name != name],
        "subsystems": [s for s in spec.subsystems if s.name != name],
        "connections": [c for c in spec.connections if c not in removed],
        "inputs": [e for e in spec.inputs if not touches(e.port)],
        "outputs": [e for e in spec.outputs if not touches(e.port)],
    }
    return spec.model_copy(update=update), removed


def set_parameters(spec: ModelSpec, path: str, parameters: dict[str, Any]) -> tuple[ModelSpec, LeafSystem]:
    """Set constructor parameters of one block (a key of a dict-valued argument such as
    ExpressionODE's `parameters` may be given directly: `{"k": 3.0}`)."""
    scopes, block = find_block_spec(spec, path)
    info = block_type(block.type)
    if not parameters:
        raise ModelSpecError(f"set_parameters needs at least one parameter for '{path}'; its parameters are "
                             f"{', '.join(p.name for p in info.parameters)}")
    known = {p.name for p in info.parameters}
    merged = {k: (dict(v) if isinstance(v, dict) else v) for k, v in block.parameters.items()}
    for key, value in parameters.items():
        if key in known:
            merged[key] = value
            continue
        holder = next((k for k, v in merged.items() if isinstance(v, dict) and key in v), None)
        if holder is None:
            close = difflib.get_close_matches(key, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            inner = sorted({k for v in merged.values() if isinstance(v, dict) for k in v})
            extra = f", or one of its equation parameters {', '.join(inner)}" if inner else ""
            raise ModelSpecError(f"{info.name} '{path}' has no parameter '{key}'{hint}; its parameters are "
                                 f"{', '.join(sorted(known))}{extra}")
        merged[holder][key] = value
    try:
        new_block = BlockSpec(type=block.type, name=block.name, parameters=merged)
    except ValueError as exc:
        raise ModelSpecError(_first_error(exc)) from None
    built = make_block(new_block, spec.parameters)
    return _replace_block(spec, scopes, new_block), built


def scope_system(spec: ModelSpec, name: str):
    """The built block or subsystem `name` of the root scope (for port lookups)."""
    from .build import _build_scope

    block = spec.block(name)
    if block is not None:
        return make_block(block, spec.parameters)
    sub = spec.subsystem(name)
    if sub is not None:
        return _build_scope(sub, dict(spec.parameters))[0]
    raise _unknown_block(spec, name)


def _port(spec: ModelSpec, ref: str, direction: str):
    try:
        name, port = split_port_ref(ref)
    except ValueError as exc:
        raise ModelSpecError(str(exc)) from None
    if "." in name:
        raise ModelSpecError(f"'{ref}': connect ports of blocks in the model itself ('block.port'); a block inside "
                             "a subsystem is reached through the subsystem's exported ports")
    return resolve_port(scope_system(spec, name), port, direction)


def connect(spec: ModelSpec, source: str, target: str) -> tuple[ModelSpec, ConnectionSpec]:
    """Wire output `source` to input `target` ("block.port", port by name or index)."""
    src = _port(spec, source, "out")
    dst = _port(spec, target, "in")
    conn = ConnectionSpec(source=f"{src.system.name}.{src.name}", target=f"{dst.system.name}.{dst.name}")
    for c in spec.connections:
        if _same_input(spec, c.target, dst):
            raise ModelSpecError(f"input '{conn.target}' is already connected to '{c.source}'; "
                                 f"disconnect('{conn.target}') first, or use another input")
    return spec.model_copy(update={"connections": [*spec.connections, conn]}), conn


def _same_input(spec: ModelSpec, ref: str, port) -> bool:
    name, p = split_port_ref(ref)
    if name != port.system.name:
        return False
    try:
        return resolve_port(port.system, p, "in").index == port.index
    except ModelSpecError:
        return False


def disconnect(spec: ModelSpec, target: str) -> tuple[ModelSpec, ConnectionSpec]:
    """Remove the connection that drives input `target`."""
    dst = _port(spec, target, "in")
    for c in spec.connections:
        if _same_input(spec, c.target, dst):
            return spec.model_copy(update={"connections": [x for x in spec.connections if x is not c]}), c
    raise ModelSpecError(f"input '{dst.system.name}.{dst.name}' is not connected; nothing to disconnect")


def _first_error(exc: ValueError) -> str:
    errors = getattr(exc, "errors", None)
    if callable(errors):
        first = errors()[0]
        loc = ".".join(str(x) for x in first.get("loc", ()))
        return f"{loc}: {first['msg']}" if loc else first["msg"]
    return str(exc)
