"""Diagram-level parameters: named `Parameter`s that a diagram holds and its blocks are built from.

```python
k = Parameter(name="k", value=3.0)
builder.add(Gain(k, name="g"))
builder.add(PID(kp=2 * k, ki=1.0, name="pid"))
diagram = builder.build(parameters={"k": k})
ctx = diagram.create_context().with_parameter("k", 5.0)   # g's gain is 5.0, pid's kp 10.0
```

A block keeps the `Parameter` (or expression) each dynamic parameter was built from
(`LeafSystem._parameter_sources`). A new value for a diagram-level parameter is a new
value for every block parameter built from it: each such expression is evaluated again with
the new value in place of the `Parameter` (`evaluate`), with JAX arithmetic, so the update
works on traced values (`jax.jit`, `jax.grad`, `vmap`) and changes no structure. The
`Parameter` objects themselves are never changed (Jaxonomy 3.1 also calls `set` on them, a
side effect this project does not copy: `Parameter.set` + `create_context` does that).

A block whose *static* parameters, or whose structure (a shape, a number of ports), came
from a diagram-level parameter cannot follow a new value at run time:
`StaticParameterError` names the block and says to rebuild.

Paths: `"k"` is a parameter of the diagram itself; `"sub.k"` one of the subdiagram `sub`
(e.g. a `ReferenceSubdiagram` instance).
"""

from __future__ import annotations

import inspect
from typing import Any, Iterator

from .errors import BuildError, ParameterError, StaticParameterError
from .parameters import Parameter, ParameterValue

__all__ = ["checked_parameters", "evaluate", "references", "find_diagram_parameter", "leaf_updates"]


def checked_parameters(parameters: dict | None, diagram_name: str) -> dict[str, Parameter]:
    """`DiagramBuilder.build(parameters=...)` checked: `{name: Parameter}`, names without dots.
    A plain value is wrapped in a `Parameter` of that name."""
    if parameters is None:
        return {}
    if not isinstance(parameters, dict):
        raise BuildError(f"diagram '{diagram_name}': parameters must be a dict {{name: Parameter}}, got "
                         f"{type(parameters).__name__}")
    out = {}
    for name, value in parameters.items():
        if not isinstance(name, str) or not name or "." in name:
            raise BuildError(f"diagram '{diagram_name}': parameter name {name!r} must be a non-empty string "
                             "without '.' (dots separate the path of a subdiagram)")
        out[name] = value if isinstance(value, Parameter) else Parameter(value, name=name)
    return out


def _children(expr: Any) -> tuple:
    """The operands of an expression, or the value a named `Parameter` wraps (itself maybe a Parameter)."""
    if isinstance(expr, ParameterValue):
        return ()
    if getattr(expr, "_op", None) is not None:
        return tuple(expr._args)
    value = getattr(expr, "_value", None)
    return (value,) if isinstance(value, Parameter) else ()


def _walk(value: Any) -> Iterator[Any]:
    """`value` and everything inside it: expression operands, list/tuple/dict items."""
    stack = [value]
    while stack:
        item = stack.pop()
        yield item
        if isinstance(item, Parameter):
            stack.extend(_children(item))
        elif isinstance(item, (list, tuple)):
            stack.extend(item)
        elif isinstance(item, dict):
            stack.extend(item.values())


def references(value: Any, target: Parameter) -> bool:
    """Whether `value` (a Parameter, an expression, or a container of them) is built from `target`."""
    return any(item is target for item in _walk(value))


def evaluate(expr: Any, env: dict[int, Any]) -> Any:
    """The value of `expr` with each `Parameter` whose id is in `env` replaced by `env[id]`.
    Arithmetic is Python's operators, so traced JAX values pass through."""
    if not isinstance(expr, Parameter):
        return expr
    if id(expr) in env:
        return env[id(expr)]
    if isinstance(expr, ParameterValue):
        return expr.get()
    if getattr(expr, "_op", None) is not None:
        return expr._op(*[evaluate(arg, env) for arg in expr._args])
    return evaluate(expr._value, env)


def find_diagram_parameter(diagram: Any, path: str) -> tuple[Any, Parameter] | None:
    """(the diagram that holds it, the Parameter) for a diagram-level parameter path ("k", "sub.k"),
    or None when `path` names none."""
    head, _, name = path.rpartition(".")
    try:
        owner = diagram.find_system_with_path(head) if head else diagram
    except KeyError:
        return None
    param = owner.parameters.get(name) if hasattr(owner, "nodes") else None  # a leaf's `parameters` are values
    return (owner, param) if isinstance(param, Parameter) else None


def _constructor_arguments(leaf: Any) -> dict[str, Any]:
    """The block's constructor arguments by name (from the call `LeafSystem.__new__` recorded)."""
    cls, args, kwargs = leaf.__dict__.get("_init_arguments", (type(leaf), (), {}))
    try:
        bound = inspect.signature(cls.__init__).bind_partial(None, *args, **kwargs)
    except TypeError:
        return {f"argument {i}": a for i, a in enumerate(args)} | dict(kwargs)
    arguments = dict(bound.arguments)
    arguments.pop(next(iter(arguments), None), None)  # self
    return arguments


def _check_not_static(leaf: Any, param: Parameter, path: str) -> None:
    """Raise when `leaf` used `param` for anything a run-time value cannot change."""
    linked = {name for name, source in leaf._parameter_sources.items() if references(source[0], param)}
    for argument, value in _constructor_arguments(leaf).items():
        if argument in linked or not references(value, param):
            continue
        what = "static parameter" if argument in leaf._static_parameters else "constructor argument"
        raise StaticParameterError(
            f"{type(leaf).__name__} '{leaf.name}': its {what} '{argument}' was built from diagram parameter "
            f"'{path}', which a context cannot change (it fixes the block's structure or is static); set the "
            f"Parameter (`.set(value)`) and create a new context, or build the block again")


def leaf_updates(diagram: Any, values: dict[str, Any]) -> list[tuple[Any, str, Any]]:
    """[(leaf, parameter name, new value)] for new values of diagram-level parameters `values`
    ({path: value}, every path one that `find_diagram_parameter` resolves)."""
    env, owners = {}, []
    for path, value in values.items():
        found = find_diagram_parameter(diagram, path)
        if found is None:
            raise ParameterError(f"diagram '{diagram.name}' has no diagram-level parameter '{path}'")
        owner, param = found
        env[id(param)] = value
        owners.append((owner, param, path))
    updates: dict[tuple[int, str], tuple[Any, str, Any]] = {}
    for owner, param, path in owners:
        for leaf in owner.leaves():
            _check_not_static(leaf, param, path)
            for name, (source, *_rest) in leaf._parameter_sources.items():
                if references(source, param):
                    updates[(id(leaf), name)] = (leaf, name, evaluate(source, env))
    return list(updates.values())
