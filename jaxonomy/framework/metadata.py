"""Block metadata, declared once next to each block class.

```python
@block_info(
    category="math",
    summary="Multiplies the input by a gain.",
    parameters={"gain": ParamDoc("Factor; a scalar or an array that broadcasts with the input.")},
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "gain * u, shaped like the broadcast of gain and u.")],
    example="Gain(2.0)",
)
class Gain(FeedthroughBlock): ...
```
Names, defaults and whether a parameter is required come from the
constructor's signature; the decorator adds descriptions, units, allowed
values and ports. The catalog (`jaxonomy.library.catalog()`), the MCP
server, `docs/blocks.md` and the model-spec validator all read
`cls.__block_info__`; there is no second list.

Port names may contain `{i}` for a family of ports whose count depends on a
parameter (`PortDoc("in_{i}", "Operand i.")`), or `{name}` for ports named by
an argument.

The decorator also records each instance's constructor arguments as
`block._constructor_arguments` (by name, defaults filled in), so a diagram of
library blocks can be written back as a model spec or a script.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import re
from typing import Any, Callable, Sequence

__all__ = ["ParamDoc", "PortDoc", "ParamSpec", "BlockInfo", "block_info", "get_block_info"]

_EMPTY = inspect.Parameter.empty


@dataclasses.dataclass(frozen=True)
class ParamDoc:
    description: str
    unit: str | None = None
    choices: tuple | None = None
    type: str | None = None  # overrides the type inferred from the default


@dataclasses.dataclass(frozen=True)
class PortDoc:
    name: str
    description: str
    shape: str = "any"

    def matches(self, port_name: str) -> bool:
        pattern = "^" + re.escape(self.name).replace(r"\{i\}", r"\d+").replace(r"\{name\}", r"[A-Za-z_]\w*") + "$"
        return re.match(pattern, port_name) is not None


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str
    type: str
    default: Any
    required: bool
    description: str
    unit: str | None = None
    choices: tuple | None = None

    def to_dict(self) -> dict:
        out = {"name": self.name, "type": self.type, "required": self.required, "description": self.description}
        if not self.required:
            out["default"] = _jsonable(self.default)
        if self.unit:
            out["unit"] = self.unit
        if self.choices:
            out["choices"] = list(self.choices)
        return out


@dataclasses.dataclass(frozen=True)
class BlockInfo:
    name: str
    cls: type
    category: str
    summary: str
    description: str
    parameters: tuple[ParamSpec, ...]
    inputs: tuple[PortDoc, ...]
    outputs: tuple[PortDoc, ...]
    differentiable: bool
    example: str
    example_args: dict
    mcp: bool  # reachable through the MCP server (no Python callables needed)

    def parameter(self, name: str) -> ParamSpec | None:
        return next((p for p in self.parameters if p.name == name), None)

    def docstring(self) -> str:
        """The block's documentation as a docstring (what `help(block_class)` shows)."""
        lines = [self.summary, ""]
        if self.description and self.description != self.summary:
            lines += [self.description, ""]
        if self.parameters:
            lines.append("Parameters:")
            for p in self.parameters:
                default = "required" if p.required else f"default {p.default!r}"
                unit = f", {p.unit}" if p.unit else ""
                choices = f"; one of {list(p.choices)}" if p.choices else ""
                lines.append(f"- `{p.name}` ({p.type}, {default}{unit}): {p.description}{choices}")
            lines.append("")
        for title, ports in (("Inputs:", self.inputs), ("Outputs:", self.outputs)):
            if ports:
                lines.append(title)
                lines += [f"- `{port.name}`: {port.description}" for port in ports]
                lines.append("")
        lines += [f"Category: {self.category}. Example: `{self.example}`"]
        return "\n".join(lines)

    def to_dict(self, brief: bool = False) -> dict:
        if brief:
            return {"name": self.name, "category": self.category, "summary": self.summary}
        return {
            "name": self.name,
            "category": self.category,
            "summary": self.summary,
            "description": self.description,
            "parameters": [p.to_dict() for p in self.parameters],
            "inputs": [dataclasses.asdict(p) for p in self.inputs],
            "outputs": [dataclasses.asdict(p) for p in self.outputs],
            "differentiable": self.differentiable,
            "example": self.example,
        }


def _jsonable(value: Any) -> Any:
    import numpy as np

    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    try:
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            return arr.tolist()
    except Exception:  # pragma: no cover - exotic defaults
        pass
    return repr(value)


def _type_of(default: Any) -> str:
    if default is _EMPTY or default is None:
        return "any"
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, (tuple, list)):
        return "array"
    if callable(default):
        return "callable"
    return "array"


_SKIP = {"self", "kwargs", "args", "name", "ui_id"}


def block_info(
    category: str,
    summary: str,
    description: str = "",
    parameters: dict[str, str | ParamDoc] | None = None,
    inputs: Sequence[PortDoc] = (),
    outputs: Sequence[PortDoc] = (),
    differentiable: bool = True,
    example: str | None = None,
    example_args: dict | None = None,
    mcp: bool = True,
) -> Callable[[type], type]:
    """Class decorator attaching a `BlockInfo` as `cls.__block_info__`.

    `example_args` are constructor arguments for the catalog's smoke test when
    some parameters have no default. Raises `TypeError` at import time when a
    constructor argument is undocumented or a documented one does not exist.
    """
    docs = dict(parameters or {})

    def decorate(cls: type) -> type:
        init = cls.__init__
        sig = inspect.signature(init)
        specs = []
        for pname, p in sig.parameters.items():
            if pname in _SKIP or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            doc = docs.get(pname)
            if doc is None:
                raise TypeError(f"block_info({cls.__name__}): parameter '{pname}' has no description")
            if isinstance(doc, str):
                doc = ParamDoc(doc)
            specs.append(ParamSpec(
                name=pname, type=doc.type or _type_of(p.default), default=None if p.default is _EMPTY else p.default,
                required=p.default is _EMPTY, description=doc.description, unit=doc.unit, choices=doc.choices,
            ))
        extra = set(docs) - {s.name for s in specs}
        if extra:
            raise TypeError(f"block_info({cls.__name__}): documented parameters {sorted(extra)} are not arguments")
        original_init = cls.__init__

        @functools.wraps(original_init)
        def init(self, *args, **kwargs):
            if "_constructor_arguments" not in self.__dict__:  # the outermost class records
                bound = sig.bind(self, *args, **kwargs)
                bound.apply_defaults()
                self._constructor_arguments = {
                    k: v for k, v in bound.arguments.items()
                    if k not in _SKIP and sig.parameters[k].kind not in (inspect.Parameter.VAR_KEYWORD,
                                                                         inspect.Parameter.VAR_POSITIONAL)
                }
            original_init(self, *args, **kwargs)

        cls.__init__ = init
        cls.__block_info__ = BlockInfo(
            name=cls.__name__, cls=cls, category=category, summary=summary, description=description or summary,
            parameters=tuple(specs), inputs=tuple(inputs), outputs=tuple(outputs), differentiable=differentiable,
            example=example or f"{cls.__name__}()", example_args=dict(example_args or {}), mcp=mcp,
        )
        # help(Block) shows the declared documentation, after the class's own docstring if it has one.
        own = cls.__dict__.get("__doc__")
        cls.__doc__ = cls.__block_info__.docstring() if not own else f"{own.rstrip()}\n\n{cls.__block_info__.docstring()}"
        return cls

    return decorate


def get_block_info(cls: type) -> BlockInfo | None:
    """The block's own `BlockInfo` (not one inherited from a base class)."""
    return cls.__dict__.get("__block_info__")
