"""Spec -> `Diagram`: blocks from the catalog, ports by name or index.

```python
diagram = build_diagram(spec)
port = find_output_port(diagram, "plant.out_0")
```
Every failure raises `ModelSpecError` naming the block, parameter or port,
what was wrong and what to do. Block metadata comes from the catalog
(`jaxonomy.library.catalog`); there is no second list of blocks here.
"""

from __future__ import annotations

import difflib
from typing import Any, Mapping

import numpy as np

from ..framework.diagram import Diagram, DiagramBuilder
from ..framework.errors import BuildError, JaxonomyError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import BlockInfo, ParamSpec
from ..framework.ports import InputPort, OutputPort
from ..framework.system_base import SystemBase
from .spec import BlockSpec, ConnectionSpec, ModelSpec, PortExport, SubsystemSpec, split_port_ref

__all__ = [
    "ModelSpecError",
    "block_type",
    "block_arguments",
    "make_block",
    "build_diagram",
    "normalize_spec",
    "resolve_port",
    "find_system",
    "find_output_port",
    "find_input_port",
    "port_names",
    "is_string_parameter",
]


class ModelSpecError(BuildError):
    """A model spec cannot be built as written."""


# Names agents use for our blocks (other tools' names); the unknown-type error suggests ours.
BLOCK_ALIASES = {
    "pidcontroller": "PID", "pidcontrol": "PID", "pi": "PID", "pd": "PID", "discretepid": "PIDDiscrete",
    "transferfcn": "TransferFunction", "tf": "TransferFunction", "statespace": "LTISystem", "ss": "LTISystem",
    "sum": "Adder", "add": "Adder", "subtract": "Adder", "product": "Multiply", "mul": "Multiply",
    "scope": "simulate's signals", "constantblock": "Constant", "stepinput": "Step", "sine": "SineWave",
    "sinewave": "SineWave", "lowpass": "LowPassFilter", "unitdelay": "UnitDelay", "zoh": "ZeroOrderHold",
}


def suggest_block_types(type_name: str, n: int = 5) -> list[str]:
    """Block types usable in a model spec that are closest to `type_name` (aliases first)."""
    from ..library.catalog import catalog

    usable = [name for name, info in catalog().items() if info.mcp]
    out = []
    alias = BLOCK_ALIASES.get(type_name.lower().replace("_", "").replace(" ", ""))
    if alias and (alias in usable or " " in alias):
        out.append(alias)
    lowered = {u.lower(): u for u in usable}
    out += [lowered[c] for c in difflib.get_close_matches(type_name.lower(), list(lowered), n=n, cutoff=0.5)]
    out += [u for u in usable if type_name.lower() in u.lower() or (len(u) > 3 and u.lower() in type_name.lower())]
    return list(dict.fromkeys(out))[:n]


def block_type(type_name: str, allow_hidden: bool = False) -> BlockInfo:
    """The catalog entry of `type_name`; the error lists the closest usable names."""
    from ..library.catalog import get_block

    try:
        info = get_block(type_name)
    except BuildError:
        close = suggest_block_types(type_name)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise ModelSpecError(f"unknown block type '{type_name}'{hint}. list_blocks(query=...) finds blocks by "
                             "what they do") from None
    if not info.mcp and not allow_hidden:
        raise ModelSpecError(
            f"block type '{info.name}' needs Python code and cannot be used in a model spec; use ExpressionODE "
            "or Expression for custom equations"
        )
    return info


def is_string_parameter(p: ParamSpec) -> bool:
    """Whether a parameter holds text (so a string value is literal, not a reference)."""
    if "str" in (p.type or ""):
        return True
    if isinstance(p.default, str):
        return True
    return bool(p.choices) and all(isinstance(c, str) for c in p.choices)


def _is_numeric(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, list):
        return all(_is_numeric(v) for v in value)
    return False


def _convert(value: Any, p: ParamSpec | None, params: Mapping[str, Any], where: str) -> Any:
    """A JSON parameter value as the Python value a block constructor takes."""
    literal_text = p is not None and is_string_parameter(p)
    if isinstance(value, str):
        if literal_text:
            return value
        if value in params:
            return _convert(params[value], p, {}, where)
        if p is not None and p.type in ("float", "int", "bool", "array"):
            raise ModelSpecError(
                f"{where}: '{value}' is not a model-level parameter; give a number, or define '{value}' in the "
                f"model's parameters (known: {sorted(params) or 'none'})"
            )
        return value
    if isinstance(value, dict):
        return {k: _convert(v, None, params, f"{where}['{k}']") for k, v in value.items()}
    if isinstance(value, list):
        items = [_convert(v, None, params, where) if isinstance(v, (str, list)) else v for v in value]
        if items and _is_numeric_like(items):
            int_typed = p is not None and ("int" in (p.type or "") or isinstance(p.default, tuple))
            if int_typed and all(isinstance(v, int) and not isinstance(v, bool) for v in items):
                return tuple(items)
            try:
                return np.asarray(items, dtype=np.float64)
            except ValueError:
                raise ModelSpecError(f"{where}: the nested lists are ragged; every row needs the same length") \
                    from None
        return items
    if p is not None and p.type == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _is_numeric_like(items: list) -> bool:
    return all(_is_numeric(v) or isinstance(v, np.ndarray) for v in items)


def block_arguments(info: BlockInfo, spec: BlockSpec, params: Mapping[str, Any] | None = None) -> dict:
    """Constructor keyword arguments of `spec`, checked against the block's metadata."""
    params = params or {}
    where = f"{info.name} '{spec.name}'"
    known = {p.name: p for p in info.parameters}
    extra = _extra_keywords(info)
    kwargs = {}
    for key, value in spec.parameters.items():
        p = known.get(key)
        if p is None and extra and key not in ("name", "ui_id"):
            # The constructor takes named extra keywords (RandomNumber's distribution parameters, e.g. loc,
            # scale) and checks them itself; here they are numbers or model parameters.
            kwargs[key] = _convert(value, ParamSpec(name=key, type="float", default=None, required=False,
                                                    description="", unit=None, choices=None),
                                   params, f"{where}, parameter '{key}'")
            continue
        if p is None:
            close = difflib.get_close_matches(key, list(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ModelSpecError(
                f"{where} has no parameter '{key}'{hint}; its parameters are {', '.join(known) or 'none'}"
            )
        value = _convert(value, p, params, f"{where}, parameter '{key}'")
        if p.choices and value not in p.choices:
            raise ModelSpecError(
                f"{where}: parameter '{key}'={value!r} is not allowed; use one of {list(p.choices)}"
            )
        kwargs[key] = value
    missing = [p.name for p in info.parameters if p.required and p.name not in kwargs]
    if missing:
        raise ModelSpecError(
            f"{where}: required parameter(s) {', '.join(missing)} missing; example: {info.example}"
        )
    return kwargs


def _extra_keywords(info: BlockInfo) -> str | None:
    """The name of the constructor's `**keywords` when it takes extra named parameters by design (not the
    `**kwargs` that only passes name/ui_id on), else None."""
    import inspect

    for p in inspect.signature(info.cls.__init__).parameters.values():
        if p.kind is p.VAR_KEYWORD and p.name != "kwargs":
            return p.name
    return None


def make_block(spec: BlockSpec, params: Mapping[str, Any] | None = None) -> LeafSystem:
    """Construct one library block from its spec."""
    info = block_type(spec.type)
    kwargs = block_arguments(info, spec, params)
    try:
        block = info.cls(name=spec.name, **kwargs)
    except JaxonomyError as exc:
        raise ModelSpecError(_with_label(str(exc), info, spec) + _reference_hint(info, kwargs, params)) from None
    except (TypeError, ValueError, IndexError, KeyError, AssertionError) as exc:
        raise ModelSpecError(
            _with_label(f"cannot build it with {kwargs}: {exc}; check the parameters against "
                        f"describe_block('{info.name}')", info, spec) + _reference_hint(info, kwargs, params)
        ) from None
    block._spec_parameters = dict(spec.parameters)  # the JSON it was built from, for the round trip
    return block


def _reference_hint(info: BlockInfo, kwargs: dict, params: Mapping[str, Any] | None) -> str:
    """A hint when a string went to a parameter that is not text (likely a missing model parameter)."""
    for p in info.parameters:
        value = kwargs.get(p.name)
        if isinstance(value, str) and not is_string_parameter(p):
            return (f" ('{value}' is not a model-level parameter; define it in the model's parameters, known: "
                    f"{sorted(params or {}) or 'none'}, or give a number)")
    return ""


def _with_label(message: str, info: BlockInfo, spec: BlockSpec) -> str:
    if f"'{spec.name}'" in message:
        return message
    return f"{info.name} '{spec.name}': {message}"


def port_names(system: SystemBase) -> str:
    ins = ", ".join(f"{p.name} ({p.index})" for p in system.input_ports) or "none"
    outs = ", ".join(f"{p.name} ({p.index})" for p in system.output_ports) or "none"
    return f"inputs: {ins}; outputs: {outs}"


def _label(system: SystemBase) -> str:
    kind = "subsystem" if isinstance(system, Diagram) else type(system).__name__
    return f"{kind} '{system.name}'"


def resolve_port(system: SystemBase, port: str | int, direction: str) -> InputPort | OutputPort:
    """The input (`direction="in"`) or output port `port` (a name or an index) of `system`."""
    ports = system.input_ports if direction == "in" else system.output_ports
    other = system.output_ports if direction == "in" else system.input_ports
    kind = "input" if direction == "in" else "output"
    text = str(port)
    for p in ports:
        if p.name == text:
            return p
    prefix = "in_" if direction == "in" else "out_"
    index = None
    if text.isdigit():
        index = int(text)
    elif text.startswith(prefix) and text[len(prefix):].isdigit() and not any(p.name == text for p in other):
        index = int(text[len(prefix):])
    if index is not None and index < len(ports):
        return ports[index]
    if any(p.name == text for p in other) or (text.isdigit() and int(text) < len(other) and not ports):
        raise ModelSpecError(
            f"'{system.name}.{text}' is an {'output' if direction == 'in' else 'input'} port, not an {kind}; "
            f"connect outputs (source) to inputs (target). {_label(system)} has {port_names(system)}"
        )
    raise ModelSpecError(f"{_label(system)} has no {kind} port '{text}'; it has {port_names(system)}")


def find_system(root: Diagram, path: str) -> SystemBase:
    try:
        return root.find_system_with_path(path)
    except KeyError:
        names = sorted(root.leaf_paths()) + [n.name for n in root.nodes if isinstance(n, Diagram)]
        close = difflib.get_close_matches(path, names, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ModelSpecError(f"no block named '{path}'{hint}; the blocks are {', '.join(names) or 'none'}") from None


def find_output_port(root: Diagram, ref: str) -> OutputPort:
    """The output port at `"block.port"` (nested paths `"sub.block.port"` allowed)."""
    block, port = _split(ref)
    return resolve_port(find_system(root, block), port, "out")


def find_input_port(root: Diagram, ref: str) -> InputPort:
    block, port = _split(ref)
    return resolve_port(find_system(root, block), port, "in")


def _split(ref: str) -> tuple[str, str]:
    try:
        return split_port_ref(ref)
    except ValueError as exc:
        raise ModelSpecError(str(exc)) from None


def build_diagram(spec: ModelSpec) -> Diagram:
    """The `Diagram` described by `spec` (model-level parameters substituted)."""
    return _build_scope(spec, dict(spec.parameters))[0]


def normalize_spec(spec: ModelSpec) -> ModelSpec:
    """`spec` with every port reference written with the port's name (`"plant.0"` -> `"plant.in_0"`)."""
    scope = _build_scope(spec, dict(spec.parameters))[1]
    return spec.model_copy(update=scope)


def _build_scope(scope: SubsystemSpec, params: dict) -> tuple[Diagram, dict]:
    builder = DiagramBuilder()
    children: dict[str, SystemBase] = {}
    subs = []
    for block in scope.blocks:
        children[block.name] = builder.add(make_block(block, params))
    for sub in scope.subsystems:
        diagram, normal = _build_scope(sub, params)
        children[sub.name] = builder.add(diagram)
        subs.append(sub.model_copy(update=normal))

    def child(ref: str) -> tuple[SystemBase, str]:
        name, port = _split(ref)
        if name not in children:
            close = difflib.get_close_matches(name, list(children), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ModelSpecError(
                f"'{ref}' in '{scope.name}': no block named '{name}'{hint}; blocks: {', '.join(children) or 'none'}"
            )
        return children[name], port

    def ref(port) -> str:
        return f"{port.system.name}.{port.name}"

    connections = []
    for c in scope.connections:
        src_sys, src_port = child(c.source)
        dst_sys, dst_port = child(c.target)
        src = resolve_port(src_sys, src_port, "out")
        dst = resolve_port(dst_sys, dst_port, "in")
        try:
            builder.connect(src, dst)
        except BuildError as exc:
            raise ModelSpecError(f"connection {c.source} -> {c.target}: {exc}") from None
        connections.append(ConnectionSpec(source=ref(src), target=ref(dst)))
    groups: dict[str, list[InputPort]] = {}
    for e in scope.inputs:  # one exported input may feed several block inputs
        sys_, port = child(e.port)
        groups.setdefault(e.name, []).append(resolve_port(sys_, port, "in"))
    for name, targets in groups.items():
        try:
            builder.export_input(targets if len(targets) > 1 else targets[0], name=name)
        except BuildError as exc:
            raise ModelSpecError(f"exported input '{name}' of '{scope.name}': {exc}") from None
    outputs = []
    for e in scope.outputs:
        sys_, port = child(e.port)
        port = resolve_port(sys_, port, "out")
        try:
            builder.export_output(port, name=e.name)
        except BuildError as exc:
            raise ModelSpecError(f"exported output '{e.name}' of '{scope.name}': {exc}") from None
        outputs.append(PortExport(name=e.name, port=ref(port)))
    inputs = [PortExport(name=name, port=ref(t)) for name, targets in groups.items() for t in targets]
    try:
        diagram = builder.build(name=scope.name)
    except BuildError as exc:
        raise ModelSpecError(f"model '{scope.name}': {exc}; add blocks with add_block") from None
    return diagram, dict(subsystems=subs, connections=connections, inputs=inputs, outputs=outputs)
