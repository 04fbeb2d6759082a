"""The simulation errors under the module path of Jaxonomy 3.1 (`jaxonomy.simulation.errors`),
and the remapping of foreign exceptions at the entry points.

The classes are those of `jaxonomy.framework.errors`. `simulate`,
`simulate_batch` and `Simulator.advance_to` raise any exception that is not a
`JaxonomyError` (an IndexError in a block callback, say) as a `SimulationError`
naming the innermost block in the traceback; `JAXONOMY_VERBOSE_TRACEBACK=1`
lets the original through.
"""

from __future__ import annotations

import functools
import os
from typing import Any, Callable

from ..framework.errors import (
    BufferFullError,
    JaxonomyError,
    OptionsError,
    SimulationError,
    StepBudgetExceededError,
    ZenoError,
)

__all__ = ["JaxonomyError", "SimulationError", "StepBudgetExceededError", "BufferFullError", "ZenoError",
           "OptionsError", "as_simulation_error", "remap_errors", "verbose_traceback"]


def _innermost_block(tb) -> Any:
    """The innermost block (a `SystemBase`) whose code appears in traceback `tb`."""
    from ..framework.system_base import SystemBase

    found = None
    while tb is not None:
        local = tb.tb_frame.f_locals
        for name in ("self", "block", "leaf", "system"):
            value = local.get(name)
            if isinstance(value, SystemBase):
                found = value
                break
        tb = tb.tb_next
    return found


_WRAPPERS: dict[type, type] = {}


def _wrapper_class(exc_type: type) -> type:
    """`SimulationError` that is also an `exc_type`, so `except IndexError` keeps working."""
    if exc_type not in _WRAPPERS:
        try:
            _WRAPPERS[exc_type] = type(f"SimulationError[{exc_type.__name__}]", (SimulationError, exc_type), {})
        except TypeError:  # a base that cannot be combined (layout conflict)
            _WRAPPERS[exc_type] = SimulationError
    return _WRAPPERS[exc_type]


def as_simulation_error(exc: BaseException) -> SimulationError:
    """`exc` (not a `JaxonomyError`) as the `SimulationError` the entry points raise.

    The message names the innermost block found in the traceback and the
    original error; `.cause` is `exc`, `.block` the block (or None). The class is
    also a subclass of `type(exc)` where Python allows it.
    """
    block = _innermost_block(exc.__traceback__)
    where = f" in {type(block).__name__} '{block.name}'" if block is not None else ""
    message = (f"simulation failed{where}: {type(exc).__name__}: {exc} (set JAXONOMY_VERBOSE_TRACEBACK=1 to see "
               "the original exception unwrapped)")
    cls = _wrapper_class(type(exc))
    err = cls.__new__(cls)
    SimulationError.__init__(err, message, cause=exc, block=block)
    err.name_path = None  # the message already names the block
    err._located = False
    return err


def verbose_traceback() -> bool:
    """Whether `JAXONOMY_VERBOSE_TRACEBACK` asks for original exceptions (1/true/yes)."""
    return os.environ.get("JAXONOMY_VERBOSE_TRACEBACK", "").lower() in ("1", "true", "yes")


def remap_errors(function: Callable) -> Callable:
    """Decorate an entry point: exceptions that are not `JaxonomyError`s leave it
    as `as_simulation_error(exc)`, unless `verbose_traceback()`."""

    @functools.wraps(function)
    def entry(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except JaxonomyError:
            raise
        except Exception as exc:
            if verbose_traceback():
                raise
            raise as_simulation_error(exc) from exc

    return entry
