"""Routing blocks: stacking and splitting signals, slicing, type conversion, buses.

A bus is a NamedTuple of signals (possibly nested), which JAX treats as a
pytree: it flows through ports, `jit`, `vmap` and `grad` like any array. Bus
types are built from their field names (`bus_type`); the same names give the
same type, so buses from different blocks compare equal in structure.
"""

from __future__ import annotations

import collections
import functools
import keyword
from typing import Any, Sequence

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ShapeError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.errors import raise_block_error as _fail
from .base import FeedthroughBlock, ReduceBlock
from .base import count_argument as _count

__all__ = [
    "Mux",
    "Demux",
    "Multiplexer",
    "Demultiplexer",
    "Slice",
    "IOPort",
    "SignalDatatypeConversion",
    "BusCreator",
    "BusSelector",
    "BusUpdate",
    "BusMerge",
    "BusPassthrough",
    "bus_type",
    "bus_fields",
    "flatten_bus",
    "unflatten_bus",
    "merge_buses",
]


def _split(block: LeafSystem, u, n: int, what: str):
    """n equal parts of u along axis 0; parts of length 1 lose that axis (so Demux inverts Mux)."""
    u = jnp.asarray(u)
    if u.ndim == 0 or u.shape[0] % n:
        raise ShapeError(f"{type(block).__name__} '{block.name}': cannot split {what} of shape {u.shape} into "
                         f"{n} equal parts; its leading axis must be a multiple of {n}")
    parts = jnp.split(u, n, axis=0)
    return tuple(p[0] if p.shape[0] == 1 else p for p in parts)


# -- stacking and splitting ---------------------------------------------------------
@block_info(
    category="routing",
    summary="Stacks its inputs along a new leading axis.",
    description="y = stack([u_0, ..., u_{n-1}]): n inputs of one shape s give shape (n, *s). Demux inverts it.",
    parameters={"n_inputs": ParamDoc("Number of inputs.", type="int")},
    inputs=[PortDoc("in_{i}", "Signal i; all the same shape.")],
    outputs=[PortDoc("out_0", "The stacked signals.", shape="(n_inputs, ...)")],
    example="Mux(3)",
    example_args={"n_inputs": 2},
)
class Mux(ReduceBlock):
    def __init__(self, n_inputs, **kwargs):
        super().__init__(0, lambda inputs: jnp.stack(inputs), **kwargs)
        n = _count(self, "n_inputs", n_inputs)
        self.declare_static_parameter("n_inputs", n)
        for _ in range(n):
            self.declare_input_port()


@block_info(
    category="routing",
    summary="Splits the leading axis of its input into n outputs.",
    description=(
        "The input's leading axis is cut into n_outputs equal parts; a part of length 1 drops that axis, so "
        "an (n, ...) input gives n outputs of shape (...) (the inverse of Mux)."
    ),
    parameters={"n_outputs": ParamDoc("Number of outputs.", type="int")},
    inputs=[PortDoc("in_0", "Signal whose leading axis is a multiple of n_outputs.")],
    outputs=[PortDoc("out_{i}", "Part i.")],
    example="Demux(3)",
    example_args={"n_outputs": 2},
)
class Demux(LeafSystem):
    def __init__(self, n_outputs, **kwargs):
        super().__init__(**kwargs)
        n = _count(self, "n_outputs", n_outputs)
        self.declare_static_parameter("n_outputs", n)
        self.declare_input_port()
        for k in range(n):
            self.declare_output_port(lambda time, state, u, k=k, **p: _split(self, u, n, "the input")[k],
                                     requires_inputs=True)


@block_info(
    category="routing",
    summary="Concatenates its inputs into one vector (hstack).",
    description="Scalars count as length-1 vectors: Multiplexer(2) of a scalar and a (2,) vector gives (3,).",
    parameters={"n_in": ParamDoc("Number of inputs.", type="int")},
    inputs=[PortDoc("in_{i}", "Scalar or vector i.")],
    outputs=[PortDoc("out_0", "The concatenated vector.", shape="(sum of sizes,)")],
    example="Multiplexer(3)",
    example_args={"n_in": 2},
)
class Multiplexer(ReduceBlock):
    def __init__(self, n_in, **kwargs):
        super().__init__(0, lambda inputs: jnp.hstack([jnp.atleast_1d(u) for u in inputs]), **kwargs)
        n = _count(self, "n_in", n_in)
        self.declare_static_parameter("n_in", n)
        for _ in range(n):
            self.declare_input_port()


@block_info(
    category="routing",
    summary="Splits a vector into n equal parts.",
    description="The (flattened) input is cut into n_out equal parts; parts of length 1 are scalars.",
    parameters={"n_out": ParamDoc("Number of outputs.", type="int")},
    inputs=[PortDoc("in_0", "Vector whose size is a multiple of n_out.")],
    outputs=[PortDoc("out_{i}", "Part i.")],
    example="Demultiplexer(3)",
    example_args={"n_out": 2},
)
class Demultiplexer(LeafSystem):
    def __init__(self, n_out, **kwargs):
        super().__init__(**kwargs)
        n = _count(self, "n_out", n_out)
        self.declare_static_parameter("n_out", n)
        self.declare_input_port()
        for k in range(n):
            self.declare_output_port(lambda time, state, u, k=k, **p: _split(self, jnp.ravel(u), n, "the vector")[k],
                                     requires_inputs=True)


def parse_slice(text: str) -> tuple:
    """A NumPy index from its text: "0:2" -> (slice(0, 2),), "1:, ::2" -> two slices, "3" -> (3,),
    "..." -> Ellipsis, "None" -> a new axis. Raises ValueError for anything else."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if part == "...":
            out.append(Ellipsis)
        elif part in ("None", "newaxis"):
            out.append(None)
        elif ":" in part:
            bits = part.split(":")
            if len(bits) > 3:
                raise ValueError(f"parse_slice({text!r}): {part!r} has {len(bits) - 1} colons; write start:stop:step")
            try:
                out.append(slice(*[int(b) if b.strip() else None for b in bits]))
            except ValueError:
                raise ValueError(f"parse_slice({text!r}): {part!r} is not start:stop:step with integers") from None
        else:
            try:
                out.append(int(part))
            except ValueError:
                raise ValueError(f"parse_slice({text!r}): {part!r} is not an integer index, a slice such as '0:2', "
                                 "'...' or 'None'") from None
    return tuple(out)


@block_info(
    category="routing",
    summary="Indexes its input with a NumPy slice written as text.",
    description=(
        "slice_ is NumPy indexing as a string: '0:2', '1:', '::-1', '2', ':, 0' (rows and columns), '..., 1', "
        "with 'None' for a new axis. y = u[slice_]."
    ),
    parameters={"slice_": ParamDoc("The index, e.g. '0:2' or ':, 1'.", type="str")},
    inputs=[PortDoc("in_0", "Array u.")],
    outputs=[PortDoc("out_0", "u[slice_].")],
    example="Slice('1:3')",
    example_args={"slice_": "0:1"},
)
class Slice(FeedthroughBlock):
    def __init__(self, slice_, **kwargs):
        super().__init__(lambda u: jnp.asarray(u)[self.index], **kwargs)
        try:
            self.index = parse_slice(slice_) if isinstance(slice_, str) else None
        except ValueError:
            self.index = None
        if self.index is None:
            _fail(self, f"slice_={slice_!r} is not NumPy indexing text such as '0:2', '1', ':, 0' or '::-1'")
        self.declare_static_parameter("slice_", slice_)


@block_info(
    category="routing",
    summary="Passes its input through unchanged (a named connection point).",
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "u.")],
)
class IOPort(FeedthroughBlock):
    def __init__(self, **kwargs):
        super().__init__(lambda u: u, **kwargs)


_DTYPES = ("float64", "float32", "float16", "bfloat16", "int64", "int32", "int16", "int8", "uint64", "uint32",
           "uint16", "uint8", "bool", "complex128", "complex64")


@block_info(
    category="routing",
    summary="Converts its input to another dtype.",
    description="y = u.astype(convert_to_type). Gradients pass through float targets; integer and bool ones stop them.",
    parameters={"convert_to_type": ParamDoc("Target dtype.", choices=_DTYPES)},
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "u in the target dtype.")],
    example="SignalDatatypeConversion('int32')",
    example_args={"convert_to_type": "float32"},
)
class SignalDatatypeConversion(FeedthroughBlock):
    def __init__(self, convert_to_type, **kwargs):
        super().__init__(lambda u: jnp.asarray(u).astype(self.dtype), **kwargs)
        if isinstance(convert_to_type, str):
            name = convert_to_type.lower()
        else:
            try:
                name = jnp.dtype(convert_to_type).name
            except TypeError:
                name = None
        if name not in _DTYPES:
            _fail(self, f"convert_to_type={convert_to_type!r} is not one of {list(_DTYPES)}")
        self.dtype = jnp.dtype(name)
        self.declare_static_parameter("convert_to_type", name)


# -- buses ----------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _bus_class(fields: tuple[str, ...]) -> type:
    return collections.namedtuple("Bus", fields)


def bus_type(field_names: Sequence[str]) -> type:
    """The NamedTuple class of a bus with these fields (the same class for the same names)."""
    names = tuple(bus_fields(field_names))
    bad = [n for n in names if not n.isidentifier() or keyword.iskeyword(n) or n.startswith("_")]
    if bad:
        raise ValueError(f"bus field names must be identifiers not starting with '_'; got {bad}: rename them "
                         "(e.g. 'x_pos' for 'x.pos' or '_x')")
    if len(set(names)) != len(names):
        raise ValueError(f"bus field names must be distinct; got {list(names)}: rename the repeated ones")
    return _bus_class(names)


def bus_fields(spec: Any) -> tuple[str, ...]:
    """Field names of a bus spec: a bus value or class, a dict, a BusCreator, a list of names, or 'a, b'."""
    if isinstance(spec, str):
        return tuple(s.strip() for s in spec.split(",") if s.strip())
    if hasattr(spec, "_fields"):
        return tuple(spec._fields)
    if isinstance(spec, BusCreator):
        return tuple(spec.field_names)
    if isinstance(spec, dict):
        return tuple(spec)
    if isinstance(spec, (list, tuple)):
        return tuple(str(s) for s in spec)
    raise TypeError(f"cannot read bus fields from {spec!r}: give field names, a bus, or a BusCreator")


def flatten_bus(bus: Any, prefix: str = "") -> dict[str, Any]:
    """`{"a": .., "b.c": ..}`: the leaves of a (nested) bus by dotted path."""
    out: dict[str, Any] = {}
    items = bus._asdict().items() if hasattr(bus, "_asdict") else bus.items() if isinstance(bus, dict) else None
    if items is None:
        return {prefix.rstrip("."): bus}
    for name, value in items:
        out.update(flatten_bus(value, f"{prefix}{name}."))
    return out


def unflatten_bus(flat: dict[str, Any]) -> Any:
    """The nested bus of a `flatten_bus` dict (order of first appearance)."""
    groups: dict[str, Any] = {}
    for path, value in flat.items():
        head, _, rest = path.partition(".")
        if rest:
            groups.setdefault(head, {})[rest] = value
        else:
            groups[head] = value
    values = {k: unflatten_bus(v) if isinstance(v, dict) else v for k, v in groups.items()}
    return bus_type(list(values))(**values)


_COLLISIONS = ("error", "first", "last")


def merge_buses(a: Any, b: Any, on_collision: str = "error") -> Any:
    """One bus with the fields of a, then the new fields of b. A field in both is an error, or is taken from
    a ('first') or from b ('last')."""
    if on_collision not in _COLLISIONS:
        raise ValueError(f"merge_buses: on_collision={on_collision!r} is not one of {list(_COLLISIONS)}")
    da = a._asdict() if hasattr(a, "_asdict") else dict(a)
    db = b._asdict() if hasattr(b, "_asdict") else dict(b)
    common = [k for k in db if k in da]
    if common and on_collision == "error":
        raise ValueError(f"merge_buses: the buses share the field(s) {common}; rename them or pass "
                         "on_collision='first' or 'last'")
    merged = dict(da)
    for k, v in db.items():
        if k not in merged or on_collision == "last":
            merged[k] = v
    return bus_type(list(merged))(**merged)


def _select(bus: Any, path: str):
    value = bus
    for part in path.split("."):
        value = getattr(value, part) if hasattr(value, "_fields") else value[part]
    return value


@block_info(
    category="routing",
    summary="Bundles its inputs into a bus (a NamedTuple), one field per input.",
    description=(
        "field_names (a list or 'a, b, c') name the fields; input i carries field_names[i]. field_shapes "
        "optionally reshapes each input to its field's shape; field_units annotates the input ports, and the "
        "output port carries {field: unit}."
    ),
    parameters={
        "field_names": ParamDoc("Names of the fields, in input order.", type="list"),
        "field_units": ParamDoc("Optional unit of each field.", type="list"),
        "field_shapes": ParamDoc("Optional shape of each field.", type="list"),
    },
    inputs=[PortDoc("in_{i}", "The signal of field field_names[i].")],
    outputs=[PortDoc("out_0", "The bus.", shape="NamedTuple")],
    example="BusCreator(['position', 'velocity'])",
    example_args={"field_names": ["a", "b"]},
)
class BusCreator(LeafSystem):
    def __init__(self, field_names, field_units=None, field_shapes=None, **kwargs):
        super().__init__(**kwargs)
        try:
            self.bus_type = bus_type(field_names)
        except (TypeError, ValueError) as exc:
            _fail(self, f"field_names={field_names!r}: {exc}")
        self.field_names = tuple(self.bus_type._fields)
        n = len(self.field_names)
        if n == 0:
            _fail(self, "field_names is empty; give at least one field")
        for name, value in (("field_units", field_units), ("field_shapes", field_shapes)):
            if value is not None and len(value) != n:
                _fail(self, f"{name} has {len(value)} entries but there are {n} fields; give one per field")
        try:
            self.field_shapes = None if field_shapes is None else [
                None if s is None else tuple(int(d) for d in np.ravel(np.asarray(s, dtype=int))) for s in field_shapes]
        except (TypeError, ValueError):
            _fail(self, f"field_shapes={field_shapes!r} must hold one shape (a tuple of ints) per field")
        self.declare_static_parameters(field_names=list(self.field_names), field_units=field_units,
                                       field_shapes=self.field_shapes)
        units = list(field_units) if field_units is not None else [None] * n
        for unit in units:
            self.declare_input_port(units=unit)
        self.declare_output_port(self._output, requires_inputs=True,
                                 units=None if field_units is None else dict(zip(self.field_names, units)))

    def _output(self, time, state, *inputs, **p):
        values = []
        for k, u in enumerate(inputs):
            shape = None if self.field_shapes is None else self.field_shapes[k]
            if shape is not None:
                u = jnp.asarray(u)
                if u.size != int(np.prod(shape)):
                    raise ShapeError(f"BusCreator '{self.name}': field '{self.field_names[k]}' expects shape "
                                     f"{shape}, got an input of shape {u.shape}")
                u = jnp.reshape(u, shape)
            values.append(u)
        return self.bus_type(*values)


@block_info(
    category="routing",
    summary="Selects fields of a bus.",
    description=(
        "field_name is a field (a dotted path such as 'state.x' reaches into nested buses) or a list of them, "
        "one output each. slice_idx optionally indexes the selected values (an int or NumPy slice text); "
        "bus_unit annotates the output port(s)."
    ),
    parameters={
        "field_name": ParamDoc("Field (or dotted path), or a list of them.", type="str"),
        "bus_unit": ParamDoc("Optional unit annotation of the output(s).", type="str"),
        "slice_idx": ParamDoc("Optional index applied to the selected value(s): an int or e.g. '0:2'.", type="str"),
    },
    inputs=[PortDoc("in_0", "The bus.", shape="NamedTuple")],
    outputs=[PortDoc("out_{i}", "The selected field i.")],
    example="BusSelector('velocity')",
    example_args={"field_name": "a"},
)
class BusSelector(LeafSystem):
    def __init__(self, field_name, bus_unit=None, slice_idx=None, **kwargs):
        super().__init__(**kwargs)
        names = [field_name] if isinstance(field_name, str) else list(field_name)
        if not names or any(not isinstance(n, str) or not all(part.isidentifier() for part in n.split("."))
                            for n in names):
            _fail(self, f"field_name={field_name!r} must be a field name (or dotted path), or a list of them")
        self.field_names = names
        self.index = None
        if slice_idx is not None:
            try:
                self.index = (int(slice_idx),) if isinstance(slice_idx, (int, np.integer)) else parse_slice(slice_idx)
            except (ValueError, TypeError):
                _fail(self, f"slice_idx={slice_idx!r} must be an int or NumPy slice text such as '0:2'")
        self.declare_static_parameters(field_name=field_name, slice_idx=slice_idx)
        self.declare_input_port()
        for path in names:
            self.declare_output_port(lambda time, state, bus, path=path, **p: self._pick(bus, path),
                                     requires_inputs=True, units=bus_unit)

    def _pick(self, bus, path):
        try:
            value = _select(bus, path)
        except (AttributeError, KeyError, TypeError):
            fields = list(flatten_bus(bus)) if hasattr(bus, "_fields") or isinstance(bus, dict) else "none"
            raise ShapeError(f"BusSelector '{self.name}': the bus has no field '{path}'; its fields are {fields}") \
                from None
        return value if self.index is None else jnp.asarray(value)[self.index]


def _spec_fields(block: LeafSystem, name: str, spec) -> tuple[str, ...]:
    try:
        return bus_fields(spec)
    except TypeError as exc:
        _fail(block, f"{name}: {exc}")


@block_info(
    category="routing",
    summary="Replaces one field of a bus.",
    description="y = the input bus with field field_name replaced by the second input (other fields unchanged).",
    parameters={
        "bus_spec": ParamDoc("Fields of the incoming bus (names, a bus, or its BusCreator).", type="list"),
        "field_name": ParamDoc("The field to replace.", type="str"),
    },
    inputs=[PortDoc("in_0", "The bus.", shape="NamedTuple"), PortDoc("in_1", "The new value of the field.")],
    outputs=[PortDoc("out_0", "The updated bus.", shape="NamedTuple")],
    example="BusUpdate(['position', 'velocity'], 'velocity')",
    example_args={"bus_spec": ["a", "b"], "field_name": "a"},
)
class BusUpdate(LeafSystem):
    def __init__(self, bus_spec, field_name, **kwargs):
        super().__init__(**kwargs)
        fields = _spec_fields(self, "bus_spec", bus_spec)
        if field_name not in fields:
            _fail(self, f"field_name={field_name!r} is not a field of the bus; its fields are {list(fields)}")
        self.field_name = field_name
        self.declare_static_parameters(bus_spec=list(fields), field_name=field_name)
        self.declare_input_port()
        self.declare_input_port()
        self.declare_output_port(self._output, requires_inputs=True)

    def _output(self, time, state, bus, value, **p):
        if hasattr(bus, "_replace"):
            return bus._replace(**{self.field_name: value})
        return {**bus, self.field_name: value}


@block_info(
    category="routing",
    summary="Merges two buses into one.",
    description=(
        "The output has the fields of bus a, then those of bus b not in a. A field in both is an error at "
        "construction (on_collision='error'), or is taken from a ('first') or from b ('last')."
    ),
    parameters={
        "bus_spec_a": ParamDoc("Fields of bus a.", type="list"),
        "bus_spec_b": ParamDoc("Fields of bus b.", type="list"),
        "on_collision": ParamDoc("What a field in both buses does.", choices=_COLLISIONS),
    },
    inputs=[PortDoc("in_0", "Bus a.", shape="NamedTuple"), PortDoc("in_1", "Bus b.", shape="NamedTuple")],
    outputs=[PortDoc("out_0", "The merged bus.", shape="NamedTuple")],
    example="BusMerge(['x', 'v'], ['u'])",
    example_args={"bus_spec_a": ["a"], "bus_spec_b": ["b"]},
)
class BusMerge(LeafSystem):
    def __init__(self, bus_spec_a, bus_spec_b, on_collision="error", **kwargs):
        super().__init__(**kwargs)
        fa = _spec_fields(self, "bus_spec_a", bus_spec_a)
        fb = _spec_fields(self, "bus_spec_b", bus_spec_b)
        if on_collision not in _COLLISIONS:
            _fail(self, f"on_collision={on_collision!r} is not one of {list(_COLLISIONS)}")
        common = [f for f in fb if f in fa]
        if common and on_collision == "error":
            _fail(self, f"bus_spec_a and bus_spec_b share the field(s) {common}; rename them or set "
                        "on_collision='first' or 'last'")
        self.on_collision = on_collision
        self.declare_static_parameters(bus_spec_a=list(fa), bus_spec_b=list(fb), on_collision=on_collision)
        self.declare_input_port()
        self.declare_input_port()
        self.declare_output_port(lambda time, state, a, b, **p: merge_buses(a, b, self.on_collision),
                                 requires_inputs=True)


@block_info(
    category="routing",
    summary="Passes a bus through unchanged.",
    inputs=[PortDoc("in_0", "A bus (or any signal).")],
    outputs=[PortDoc("out_0", "The same bus.")],
)
class BusPassthrough(FeedthroughBlock):
    def __init__(self, **kwargs):
        super().__init__(lambda u: u, **kwargs)
