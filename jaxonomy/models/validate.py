"""What stops a spec from simulating: a list of problems, each naming the block, port and fix.

```python
problems = validate_spec(spec)
if not problems:
    results = jx.simulate(build_diagram(spec), ...)
```
Checks, in order: blocks build (types, parameters), connections resolve and
drive each input at most once, every input is driven, no algebraic loop, and
the shapes flowing through the diagram fit (by abstract evaluation, no
compilation).
"""

from __future__ import annotations

import dataclasses
from typing import Any


from ..framework.errors import AlgebraicLoopError, JaxonomyError
from ..framework.plan import get_plan
from ..framework.validate import traced_problems
from .build import ModelSpecError, _build_scope, make_block, resolve_port
from .spec import ModelSpec, SubsystemSpec, split_port_ref

__all__ = ["Problem", "validate_spec"]


@dataclasses.dataclass(frozen=True)
class Problem:
    """One reason a model will not simulate."""

    kind: str  # empty | bad_block | bad_connection | unconnected_input | algebraic_loop | shape_mismatch | ...
    message: str
    fix: str
    block: str | None = None
    port: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


def _scope_problems(scope: SubsystemSpec, params: dict, prefix: str) -> list[Problem]:
    problems: list[Problem] = []
    systems: dict[str, Any] = {}
    for block in scope.blocks:
        try:
            systems[block.name] = make_block(block, params)
        except ModelSpecError as exc:
            problems.append(Problem("bad_block", str(exc), "fix the block with set_parameters (describe_block "
                                    f"shows its parameters) or remove_block('{prefix}{block.name}')",
                                    block=f"{prefix}{block.name}"))
    for sub in scope.subsystems:
        inner = _scope_problems(sub, params, f"{prefix}{sub.name}.")
        problems.extend(inner)
        if not inner:
            systems[sub.name] = _build_scope(sub, params)[0]

    driven: dict[tuple[str, int], str] = {}

    def port(ref: str, direction: str, what: str):
        name, p = split_port_ref(ref)
        if name not in systems:
            if name not in scope.names():
                problems.append(Problem("bad_connection", f"{what} '{prefix}{ref}': no block named '{name}'",
                                        f"remove it with disconnect, or add_block a block named '{name}'",
                                        block=f"{prefix}{name}"))
            return None
        try:
            return resolve_port(systems[name], p, direction)
        except ModelSpecError as exc:
            problems.append(Problem("bad_connection", f"{what}: {exc}", "reconnect using one of the ports listed",
                                    block=f"{prefix}{name}", port=p))
            return None

    for c in scope.connections:
        src = port(c.source, "out", f"connection {c.source} -> {c.target}")
        dst = port(c.target, "in", f"connection {c.source} -> {c.target}")
        if src is None or dst is None:
            continue
        key = (dst.system.name, dst.index)
        if key in driven:
            problems.append(Problem("bad_connection", f"input '{prefix}{dst.system.name}.{dst.name}' is driven twice "
                                    f"(by {driven[key]} and {c.source})", f"disconnect('{c.target}') and keep one",
                                    block=f"{prefix}{dst.system.name}", port=dst.name))
        driven[key] = c.source
    for e in scope.inputs:
        dst = port(e.port, "in", f"exported input '{e.name}'")
        if dst is not None:
            driven[(dst.system.name, dst.index)] = f"exported input '{e.name}'"
    for e in scope.outputs:
        port(e.port, "out", f"exported output '{e.name}'")

    unused = [f"{n}.{p.name}" for n, s in systems.items() for p in s.output_ports
              if not any(split_port_ref(c.source)[0] == n for c in scope.connections)]
    for name, system in systems.items():
        for p in system.input_ports:
            if (name, p.index) not in driven:
                # Never propose a block's own output (a self-loop is an algebraic loop or a wrong wire).
                others = [u for u in unused if split_port_ref(u)[0] != name]
                hint = f"'{others[0]}'" if others else "'<block>.out_0'"
                problems.append(Problem(
                    "unconnected_input", f"input '{prefix}{name}.{p.name}' is not connected",
                    f"connect({hint}, '{name}.{p.name}')" + (f"; free outputs: {', '.join(others[:5])}" if others
                                                                else "; add a source block (Constant, Step) first"),
                    block=f"{prefix}{name}", port=p.name))
    return problems


def validate_spec(spec: ModelSpec) -> list[Problem]:
    """Every problem that would stop `spec` from simulating; empty means it will simulate."""
    if spec.count_blocks() == 0:
        return [Problem("empty", f"model '{spec.name}' has no blocks", "add blocks with add_block")]
    problems = _scope_problems(spec, dict(spec.parameters), "")
    if problems:
        return problems
    try:
        diagram = _build_scope(spec, dict(spec.parameters))[0]
    except ModelSpecError as exc:
        return [Problem("bad_model", str(exc), "fix the part named in the message")]
    try:
        get_plan(diagram)
    except AlgebraicLoopError as exc:
        return [Problem("algebraic_loop", str(exc), "put a block with state (Integrator, UnitDelay, a transfer "
                        "function) in the loop, or remove one of its connections")]
    except JaxonomyError as exc:
        return [Problem("bad_model", str(exc), "fix the part named in the message")]
    return _shape_problems(diagram)


def _shape_problems(diagram) -> list[Problem]:
    """Shape errors found by tracing every callback abstractly (`traced_problems`), one per block."""
    return [Problem("shape_mismatch", p.message,
                    "check the shapes (and sizes) of the signals feeding this block, its state and its parameters",
                    block=p.block, port=p.port)
            for p in traced_problems(get_plan(diagram))]
