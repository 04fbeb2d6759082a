"""The error hierarchy.

Every message names the block, port or parameter at fault, says what was wrong
and what to do about it.
"""

from __future__ import annotations

from typing import Any, NoReturn

__all__ = [
    "JaxonomyError",
    "BuildError",
    "BuilderError",
    "SystemNameNotUniqueError",
    "EmptyDiagramError",
    "DisconnectedInputError",
    "InputNotConnectedError",
    "ParameterError",
    "StaticParameterError",
    "AlgebraicLoopError",
    "ShapeError",
    "SimulationError",
    "StepBudgetExceededError",
    "BufferFullError",
    "ZenoError",
    "OptionsError",
    "block_label",
    "block_error",
    "raise_block_error",
]


class JaxonomyError(Exception):
    """Base class of every error the package raises on purpose."""


class BuildError(JaxonomyError):
    """A diagram or block cannot be built as described."""


class BuilderError(BuildError):
    """Misuse of `DiagramBuilder` (bad connection, block added twice, ...)."""


class SystemNameNotUniqueError(BuilderError):
    """Two children of one diagram share a name."""


class EmptyDiagramError(BuilderError):
    """`build()` was called on a builder with no systems."""


class DisconnectedInputError(BuildError):
    """An exported input port does not lead to any block input."""


class InputNotConnectedError(BuildError):
    """A block input is needed but nothing drives it."""


class ParameterError(JaxonomyError, ValueError):
    """A parameter has a bad value, or does not exist."""


class StaticParameterError(ParameterError, TypeError):
    """A static parameter was changed where only dynamic ones may change."""


class AlgebraicLoopError(BuildError):
    """Direct-feedthrough ports form a cycle."""


class ShapeError(BuildError, ValueError):
    """A callback returned an array of the wrong shape."""


class SimulationError(JaxonomyError, RuntimeError):
    """The simulation could not proceed (non-finite state, solver failure, ...)."""


class StepBudgetExceededError(SimulationError):
    """The step budget ran out before the end time."""


class BufferFullError(SimulationError):
    """A fixed recording buffer (traced mode) was too small."""


class ZenoError(SimulationError):
    """Events accumulate in time: the model chatters."""


class OptionsError(JaxonomyError, ValueError):
    """Unknown or conflicting simulator options."""


def block_label(block: Any) -> str:
    """`Gain 'g'`: how messages name a block."""
    return f"{type(block).__name__} '{block.name}'"


def block_error(block: Any, message: str) -> ParameterError:
    """A `ParameterError` whose message starts with the block's label."""
    return ParameterError(f"{block_label(block)}: {message}")


def raise_block_error(block: Any, message: str) -> NoReturn:
    raise block_error(block, message)
