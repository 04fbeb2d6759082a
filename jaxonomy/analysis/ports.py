"""Naming ports for analysis: port objects, "block.path.port" strings, or root port indices.

`port_from_spec` turns any of these into a port; `leaf_targets` and
`leaf_output` resolve a port to the leaf block inputs/outputs of an
`EvaluationPlan`; `port_label` is the "path.port_name" used in messages and names.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..framework.errors import BuildError
from ..framework.leaf_system import LeafSystem
from ..framework.ports import InputPort, OutputPort

__all__ = ["PortSpec", "port_from_spec", "port_label", "leaf_targets", "leaf_output", "as_list"]

PortSpec = Any  # an InputPort/OutputPort, "block.path.port" (index or name), or an int index of the root's ports


def _port_index(system, spec: str, kind: str, whole: str) -> int:
    ports = system.input_ports if kind == "input" else system.output_ports
    if spec.lstrip("-").isdigit():
        k = int(spec)
        if not 0 <= k < len(ports):
            raise BuildError(f"{kind} '{whole}': {type(system).__name__} '{system.name}' has {len(ports)} {kind} "
                             f"port(s) ({[p.name for p in ports]}); index {k} is out of range")
        return k
    for port in ports:
        if port.name == spec:
            return port.index
    raise BuildError(f"{kind} '{whole}': {type(system).__name__} '{system.name}' has no {kind} port '{spec}'; "
                     f"its {kind} ports are {[p.name for p in ports]}")


def port_from_spec(root, spec: PortSpec, kind: str):
    port_type = InputPort if kind == "input" else OutputPort
    if isinstance(spec, port_type):
        return spec
    if isinstance(spec, (InputPort, OutputPort)):
        raise BuildError(f"{spec!r} is an {spec.direction}put port, but an {kind} port was expected here")
    if isinstance(spec, (int, np.integer)):
        ports = root.input_ports if kind == "input" else root.output_ports
        return ports[int(spec)]
    if isinstance(spec, str):
        path, _, port = spec.rpartition(".")
        if not path:
            raise BuildError(f"{kind} '{spec}' must look like 'block.port' (port index or name), "
                             "e.g. 'plant.0'")
        if isinstance(root, LeafSystem):
            if path != root.name:
                raise BuildError(f"{kind} '{spec}': the system is the single block '{root.name}'")
            system = root
        else:
            try:
                system = root.find_system_with_path(path)
            except KeyError as exc:
                raise BuildError(f"{kind} '{spec}': {exc.args[0]}") from None
        index = _port_index(system, port, kind, spec)
        return (system.input_ports if kind == "input" else system.output_ports)[index]
    raise BuildError(f"cannot use {spec!r} as an {kind} port; pass a port, 'block.port' or an index")


def port_label(root, port) -> str:
    if port.system is root and not isinstance(root, LeafSystem):
        return port.name  # a diagram's own (exported) port
    names = []
    system = port.system
    while system is not None and system is not root:
        names.append(system.name)
        system = system.parent
    path = ".".join(reversed(names)) or port.system.name
    return f"{path}.{port.name}"


def leaf_targets(plan, port: InputPort) -> list[tuple[int, int]]:
    """The leaf inputs an input port drives (an exported diagram input may drive several)."""
    system = port.system
    if isinstance(system, LeafSystem):
        if system.system_id not in plan.index:
            raise BuildError(f"input port {port.name} of '{system.name}' is not part of '{plan.root.name}'")
        return [(plan.index[system.system_id], port.index)]
    if system is plan.root:
        return [(i, k) for i, srcs in enumerate(plan.sources) for k, s in enumerate(srcs)
                if s.kind == "external" and s.port == port.index]
    _, targets = system.exported_inputs[port.index]
    out = []
    for target in targets:
        out.extend(leaf_targets(plan, target))
    return out


def leaf_output(plan, port: OutputPort) -> tuple[int, int]:
    inner = port
    while not isinstance(inner.system, LeafSystem):
        inner = inner.inner
    if inner.system.system_id not in plan.index:
        raise BuildError(f"output port {port.name} of '{inner.system.name}' is not part of '{plan.root.name}'")
    return plan.index[inner.system.system_id], inner.index


def as_list(specs) -> list:
    if specs is None:
        return []
    if isinstance(specs, (list, tuple)):
        return list(specs)
    return [specs]
