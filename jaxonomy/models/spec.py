"""The declarative model spec: a JSON-serialisable description of a diagram.

```python
spec = ModelSpec(
    name="msd",
    parameters={"k": 2.0},
    blocks=[
        BlockSpec(type="Constant", name="force", parameters={"value": 1.0}),
        BlockSpec(type="ExpressionODE", name="plant", parameters={
            "states": ["x", "v"], "equations": ["v", "-k*x + u"], "inputs": ["u"],
            "parameters": {"k": "k"}}),
    ],
    connections=[ConnectionSpec(source="force.out_0", target="plant.u")],
    stop_time=5.0,
)
diagram = build_diagram(spec)          # jaxonomy.models.build
```

- A block is a library block type (the catalog name), a name unique in its
  scope (no '.') and constructor parameters.
- Parameter values are JSON numbers, booleans, arrays (nested lists), strings
  (for string-typed parameters) or the name of a model-level parameter
  (`parameters` of the `ModelSpec`); a string is a reference exactly when it
  names one and the block parameter is not string-typed. Nothing is ever
  evaluated with `eval` or `exec`.
- A connection goes from `"block.port"` (an output) to `"block.port"` (an
  input); a port is named (`"out_0"`, `"u"`) or indexed (`"0"`).
- A subsystem is a nested scope with its own blocks and connections; its
  exported `inputs`/`outputs` are its ports in the parent scope.
"""

from __future__ import annotations

import math
import re
from typing import Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..simulation.options import DEFAULT_ATOL, DEFAULT_RTOL
from ..simulation.solvers import SOLVER_NAMES

__all__ = [
    "BlockSpec",
    "ConnectionSpec",
    "PortExport",
    "SolverSpec",
    "SubsystemSpec",
    "ModelSpec",
    "ParameterValue",
    "SCHEMA_VERSION",
    "split_port_ref",
    "model_json_schema",
]

SCHEMA_VERSION = 1
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")

# JSON values a parameter may hold (the pydantic type is `Any`, checked below).
ParameterValue = Union[float, int, bool, str, list, dict, None]


def _check_json_value(value: Any, where: str, depth: int = 0) -> None:
    if depth > 8:
        raise ValueError(f"{where}: value is nested more than 8 levels deep")
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: {value} is not a finite number; use a finite value")
        return
    if isinstance(value, list):
        for v in value:
            _check_json_value(v, where, depth + 1)
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: mapping keys must be strings, got {k!r}")
            _check_json_value(v, where, depth + 1)
        return
    raise ValueError(f"{where}: {type(value).__name__} values are not allowed; use numbers, lists, strings or "
                     "mappings of those")


def _check_name(name: str, what: str) -> str:
    if not _NAME.match(name or ""):
        raise ValueError(f"{what} name {name!r} is not allowed; use letters, digits, '_' or '-', starting with a "
                         "letter or '_' (no '.', which separates block and port)")
    if len(name) > 64:
        raise ValueError(f"{what} name {name[:20]!r}... is longer than 64 characters")
    return name


def split_port_ref(ref: str) -> tuple[str, str]:
    """`"block.port"` -> `("block", "port")`; nested `"sub.block.port"` -> `("sub.block", "port")`."""
    if not isinstance(ref, str) or "." not in ref:
        raise ValueError(f"port reference {ref!r} must look like 'block.port', e.g. 'plant.out_0' or 'pid.0'")
    block, _, port = ref.rpartition(".")
    if not block or not port:
        raise ValueError(f"port reference {ref!r} must look like 'block.port', e.g. 'plant.out_0' or 'pid.0'")
    return block, port


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class BlockSpec(_Strict):
    """One library block: its catalog type, its name and constructor parameters."""

    type: str = Field(description="Block type, a name from the catalog (list_blocks), e.g. 'Gain'.")
    name: str = Field(description="Block name, unique in its scope; letters, digits, '_' or '-'.")
    parameters: dict[str, Any] = Field(
        default_factory=dict,
        description="Constructor parameters: JSON numbers, arrays, strings, or names of model-level parameters.",
    )

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        return _check_name(v, "block")

    @field_validator("parameters")
    @classmethod
    def _values_ok(cls, v: dict) -> dict:
        for key, value in v.items():
            _check_json_value(value, f"parameter '{key}'")
        return v


class ConnectionSpec(_Strict):
    """A wire from an output port to an input port, both written "block.port"."""

    source: str = Field(description="Output port, 'block.port' (port by name or index), e.g. 'pid.out_0'.")
    target: str = Field(description="Input port, 'block.port' (port by name or index), e.g. 'plant.0'.")

    @field_validator("source", "target")
    @classmethod
    def _ref_ok(cls, v: str) -> str:
        split_port_ref(v)
        return v


class PortExport(_Strict):
    """A port of a (sub)system: `name` outside, `port` ("block.port") inside."""

    name: str = Field(description="Name of the exported port, as seen from the enclosing scope.")
    port: str = Field(description="The inner port, 'block.port'.")

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        return _check_name(v, "exported port")

    @field_validator("port")
    @classmethod
    def _ref_ok(cls, v: str) -> str:
        split_port_ref(v)
        return v


class SolverSpec(_Strict):
    """Solver settings (a subset of `SimulatorOptions`)."""

    method: Literal[SOLVER_NAMES] = Field("auto", description="ODE solver.")
    rtol: float = Field(DEFAULT_RTOL, gt=0, le=0.1, description="Relative tolerance.")
    atol: float = Field(DEFAULT_ATOL, gt=0, le=0.1, description="Absolute tolerance.")
    max_step: float | None = Field(None, gt=0, description="Largest solver step (also the rk4 step), seconds.")


class SubsystemSpec(_Strict):
    """A scope of blocks, nested subsystems and connections."""

    name: str = Field(description="Name, unique in the enclosing scope.")
    description: str | None = Field(None, description="What the (sub)system models.")
    blocks: list[BlockSpec] = Field(default_factory=list)
    subsystems: list["SubsystemSpec"] = Field(default_factory=list)
    connections: list[ConnectionSpec] = Field(default_factory=list)
    inputs: list[PortExport] = Field(default_factory=list, description="Exported input ports.")
    outputs: list[PortExport] = Field(default_factory=list, description="Exported output ports.")

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        return _check_name(v, "model")

    @model_validator(mode="after")
    def _unique_names(self) -> "SubsystemSpec":
        seen: set[str] = set()
        for name in [b.name for b in self.blocks] + [s.name for s in self.subsystems]:
            if name in seen:
                raise ValueError(f"the name '{name}' is used twice in '{self.name}'; give every block its own name")
            seen.add(name)
        return self

    # -- lookups ------------------------------------------------------------
    def block(self, name: str) -> BlockSpec | None:
        return next((b for b in self.blocks if b.name == name), None)

    def subsystem(self, name: str) -> "SubsystemSpec | None":
        return next((s for s in self.subsystems if s.name == name), None)

    def names(self) -> list[str]:
        return [b.name for b in self.blocks] + [s.name for s in self.subsystems]

    def count_blocks(self) -> int:
        return len(self.blocks) + sum(s.count_blocks() for s in self.subsystems)


class ModelSpec(SubsystemSpec):
    """A whole model: a root scope plus model-level parameters, solver and stop time."""

    schema_version: int = Field(SCHEMA_VERSION, description="Version of this schema.")
    parameters: dict[str, Any] = Field(
        default_factory=dict,
        description="Model-level parameters (numbers or arrays); block parameters may name them.",
    )
    solver: SolverSpec = Field(default_factory=SolverSpec)
    stop_time: float = Field(10.0, gt=0, description="Default stop time of a simulation, seconds.")

    @field_validator("parameters")
    @classmethod
    def _params_ok(cls, v: dict) -> dict:
        for key, value in v.items():
            _check_name(key, "model parameter")
            _check_json_value(value, f"model parameter '{key}'")
            if isinstance(value, (str, dict)) or value is None:
                raise ValueError(f"model parameter '{key}' must be a number or an array, got {value!r}")
        return v

    @field_validator("schema_version")
    @classmethod
    def _version_ok(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            raise ValueError(f"schema_version {v} is not supported; this version reads {SCHEMA_VERSION}")
        return v


SubsystemSpec.model_rebuild()


def model_json_schema() -> dict:
    """The JSON Schema of `ModelSpec` (what `tool_specs/model_spec.schema.json` holds)."""
    return ModelSpec.model_json_schema()
