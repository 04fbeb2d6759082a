"""The error hierarchy.

Every message names the block, port or parameter at fault, says what was wrong
and what to do about it.

The hierarchy has the names and bases of Jaxonomy 3.1 (`jaxonomy.framework.error`
re-exports it under that path): `StaticError` covers every problem found before
a run, `BlockRuntimeError` a block failing during one. The project's own classes
sit inside it (`BuildError` and `ParameterError` are `StaticError`s). Each class
takes the message positionally and, optionally, keywords that locate the fault:

```python
from jaxonomy.framework.error import BlockRuntimeError, StaticError

err = StaticError("bad gain", name_path=["ctrl", "k"], parameter_name="gain")
assert str(err) == "bad gain in block ctrl.k with parameter 'gain'"
```
"""

from __future__ import annotations

from typing import Any, NoReturn

__all__ = [
    "JaxonomyError",
    "StaticError",
    "BuildError",
    "BuilderError",
    "SystemNameNotUniqueError",
    "EmptyDiagramError",
    "DisconnectedInputError",
    "InputNotConnectedError",
    "BlockParameterError",
    "ParameterError",
    "StaticParameterError",
    "AlgebraicLoopError",
    "ShapeError",
    "ShapeMismatchError",
    "DtypeMismatchError",
    "CallbackIsNotDifferentiableError",
    "LegacyBlockConfigurationError",
    "BlockRuntimeError",
    "PythonScriptError",
    "BlockInitializationError",
    "ModelInitializationError",
    "SimulationError",
    "StepBudgetExceededError",
    "BufferFullError",
    "ZenoError",
    "OptionsError",
    "ErrorCollector",
    "block_label",
    "block_error",
    "raise_block_error",
]

_LOCATION_KEYWORDS = ("system", "system_id", "name_path", "ui_id_path", "port_index", "port_name",
                      "port_direction", "parameter_name", "loop")


class JaxonomyError(Exception):
    """Base class of every error the package raises on purpose.

    `JaxonomyError(message=None, *, system=None, system_id=None, name_path=None,
    ui_id_path=None, port_index=None, port_name=None, port_direction=None,
    parameter_name=None, loop=None)`. The keywords locate the fault; when any is
    given (or no message), `str()` appends " in block a.b", " at input port ...",
    " with parameter ..." and ": <cause>" (the exception this one was raised
    from). Errors built from a message alone print the message unchanged.
    """

    def __init__(self, message: str | None = None, *, system: Any = None, system_id: Any = None,
                 name_path: Any = None, ui_id_path: Any = None, port_index: int | None = None,
                 port_name: str | None = None, port_direction: str | None = None,
                 parameter_name: str | None = None, loop: Any = None):
        super().__init__(*(() if message is None else (message,)))
        self.message = message
        self.system = system
        self.system_id = system_id if system_id is not None else getattr(system, "system_id", None)
        if name_path is None and system is not None:
            name_path = _name_path(system)
        self.name_path = None if name_path is None else [str(n) for n in name_path]
        self.ui_id_path = ui_id_path
        self.port_index = port_index
        self.port_name = port_name
        self.port_direction = port_direction
        self.parameter_name = parameter_name
        self.loop = loop
        self._located = message is None or any(
            v is not None for v in (system, system_id, name_path, ui_id_path, port_index, port_name,
                                    port_direction, parameter_name, loop))

    @property
    def block_name(self) -> str | None:
        """The dotted path of the block at fault ("ctrl.gain"), or None."""
        if self.name_path:
            return ".".join(self.name_path)
        return None if self.system is None else getattr(self.system, "name", None)

    def caused_by(self, exc_type: type) -> bool:
        """Whether this error, or one in its chain of causes, is an `exc_type`."""
        seen: set[int] = set()
        exc: BaseException | None = self
        while exc is not None and id(exc) not in seen:
            if isinstance(exc, exc_type):
                return True
            seen.add(id(exc))
            exc = exc.__cause__ or exc.__context__
        return False

    def __str__(self) -> str:
        text = "" if self.message is None else str(self.message)
        if not self._located:
            return text
        if self.block_name:
            text += f" in block {self.block_name}"
        if self.port_name is not None or self.port_index is not None:
            direction = {"in": "input", "out": "output"}.get(self.port_direction, self.port_direction or "")
            which = f"'{self.port_name}'" if self.port_name is not None else f"{self.port_index}"
            text += f" at {direction + ' ' if direction else ''}port {which}"
        if self.parameter_name is not None:
            text += f" with parameter '{self.parameter_name}'"
        if self.loop:
            text += " in the loop " + " -> ".join(_describe(p) for p in self.loop)
        if self.__cause__ is not None:
            text += f": {self.__cause__}"
        return text.strip()

    def __reduce__(self):
        # Pickling (MCP worker processes) keeps the class, the rendered message and the
        # plain attributes; references to systems and ports stay behind.
        state = {k: v for k, v in self.__dict__.items()
                 if k not in ("system", "loop", "parameter", "block", "port", "cause")}
        state.update(message=str(self), _located=False)
        return (_rebuild, (type(self), str(self)), state)


def _rebuild(cls: type, message: str) -> "JaxonomyError":
    err = cls.__new__(cls)
    JaxonomyError.__init__(err, message)
    return err


def _name_path(system: Any) -> list[str]:
    names = []
    while system is not None:
        names.append(system.name)
        system = getattr(system, "parent", None)
    # The root diagram's name is not part of a block's path.
    return list(reversed(names[:-1] if len(names) > 1 else names))


def _describe(item: Any) -> str:
    system = getattr(item, "system", None)
    if system is not None:
        return f"{system.name}.{getattr(item, 'name', '')}"
    return str(item)


class StaticError(JaxonomyError):
    """A problem found before a run: building, checking or configuring a model."""


class BuildError(StaticError):
    """A diagram or block cannot be built as described."""


class BuilderError(BuildError):
    """Misuse of `DiagramBuilder` (bad connection, block added twice, ...)."""


class SystemNameNotUniqueError(BuilderError):
    """Two children of one diagram share a name."""


class EmptyDiagramError(BuilderError):
    """`build()` was called on a builder with no systems."""


class InputNotConnectedError(BuildError):
    """A block input is needed but nothing drives it."""


class DisconnectedInputError(BuilderError, InputNotConnectedError):
    """An exported input port does not lead to any block input."""


class BlockParameterError(StaticError):
    """A block was given a parameter value it cannot use."""


class ParameterError(BlockParameterError, ValueError):
    """A parameter has a bad value, or does not exist.

    `ParameterError(message)` or, as in Jaxonomy 3.1, `ParameterError(parameter, **kw)`
    with the `Parameter` object at fault first (its name becomes `parameter_name`).
    """

    def __init__(self, *args: Any, **kwargs: Any):
        self.parameter = None
        if args and args[0] is not None and not isinstance(args[0], str):
            self.parameter, args = args[0], args[1:]
            kwargs.setdefault("parameter_name", getattr(self.parameter, "name", None))
        super().__init__(*args, **kwargs)


class StaticParameterError(ParameterError, TypeError):
    """A static parameter was changed where only dynamic ones may change."""


class AlgebraicLoopError(BuildError):
    """Direct-feedthrough ports form a cycle."""


class ShapeMismatchError(BuildError, ValueError):
    """An array has the wrong shape.

    `ShapeMismatchError(message)`, or `ShapeMismatchError(expected_shape, actual_shape, **kw)`
    as in Jaxonomy 3.1 (keywords work too).
    """

    def __init__(self, expected_shape: Any = None, actual_shape: Any = None, message: str | None = None,
                 **kwargs: Any):
        if isinstance(expected_shape, str):  # the message form
            message, expected_shape = expected_shape, None
        self.expected_shape = expected_shape
        self.actual_shape = actual_shape
        if message is None and (expected_shape is not None or actual_shape is not None):
            message = f"expected shape {expected_shape}, got {actual_shape}"
        super().__init__(message, **kwargs)


ShapeError = ShapeMismatchError  # the project's name for it


class DtypeMismatchError(BuildError, TypeError):
    """An array has the wrong dtype: `DtypeMismatchError(expected_dtype, actual_dtype, **kw)`."""

    def __init__(self, expected_dtype: Any = None, actual_dtype: Any = None, message: str | None = None,
                 **kwargs: Any):
        if isinstance(expected_dtype, str) and actual_dtype is None:
            message, expected_dtype = expected_dtype, None
        self.expected_dtype = expected_dtype
        self.actual_dtype = actual_dtype
        if message is None and (expected_dtype is not None or actual_dtype is not None):
            message = f"expected dtype {expected_dtype}, got {actual_dtype}"
        super().__init__(message, **kwargs)


class CallbackIsNotDifferentiableError(StaticError):
    """A callback that must be differentiated (autodiff run) cannot be."""


class LegacyBlockConfigurationError(StaticError):
    """A block was configured in a form that is no longer supported."""


class BlockRuntimeError(JaxonomyError):
    """A block failed while the model ran (raised from a callback)."""


class PythonScriptError(BlockRuntimeError):
    """The user code of a `CustomPythonBlock` failed."""


class BlockInitializationError(JaxonomyError):
    """A block's `initialize` failed."""


class ModelInitializationError(JaxonomyError):
    """A model (a loaded spec) could not be set up."""


class SimulationError(JaxonomyError, RuntimeError):
    """The simulation could not proceed (non-finite state, solver failure, ...).

    `.cause` is the exception it wraps (when `simulate` wrapped one), `.block` the
    block found at fault (or None) and `.port` the port (or None).
    """

    def __init__(self, message: str | None = None, *, cause: BaseException | None = None, block: Any = None,
                 port: Any = None, **kwargs: Any):
        if block is not None:
            kwargs.setdefault("system", block)
        super().__init__(message, **kwargs)
        self.cause = cause
        self.block = block
        self.port = port


class StepBudgetExceededError(SimulationError):
    """The step budget ran out before the end time."""


class BufferFullError(SimulationError):
    """A fixed recording buffer (traced mode) was too small."""


class ZenoError(SimulationError):
    """Events accumulate in time: the model chatters."""


class OptionsError(JaxonomyError, ValueError):
    """Unknown or conflicting simulator options."""


class ErrorCollector:
    """Collects `JaxonomyError`s instead of stopping at the first one.

    ```python
    collector = ErrorCollector()
    with collector:
        raise StaticError("first")
    with collector:
        raise StaticError("second")
    assert [str(e) for e in collector.errors] == ["first", "second"]
    ```
    Other exceptions pass through. `raise_if_any()` raises the first collected error.
    """

    def __init__(self) -> None:
        self.errors: list[JaxonomyError] = []

    def add(self, error: JaxonomyError) -> None:
        self.errors.append(error)

    def __len__(self) -> int:
        return len(self.errors)

    def __bool__(self) -> bool:
        return bool(self.errors)

    def __enter__(self) -> "ErrorCollector":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is not None and isinstance(exc, JaxonomyError):
            self.errors.append(exc)
            return True
        return False

    def raise_if_any(self) -> None:
        if self.errors:
            raise self.errors[0]


def block_label(block: Any) -> str:
    """`Gain 'g'`: how messages name a block."""
    return f"{type(block).__name__} '{block.name}'"


def block_error(block: Any, message: str) -> ParameterError:
    """A `ParameterError` whose message starts with the block's label."""
    return ParameterError(f"{block_label(block)}: {message}")


def raise_block_error(block: Any, message: str) -> NoReturn:
    raise block_error(block, message)
