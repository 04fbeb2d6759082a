"""Turning expected failures into `ToolError`s whose first line says what to do.

The SDK shows a `ToolError`'s message to the model; any other exception
reaches the client only as "Error executing tool NAME". So every failure a
user can cause is translated here.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Iterator

from mcp.server.mcpserver.exceptions import ToolError
from pydantic import ValidationError

from jaxonomy.models.engine import JaxonomyError

__all__ = ["ToolError", "translate_errors", "first_validation_error", "describe_unexpected"]

log = logging.getLogger("jaxonomy.mcp")


def first_validation_error(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:3]:
        loc = ".".join(str(x) for x in err.get("loc", ()))
        msg = err.get("msg", "")
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        parts.append(f"{loc}: {msg}" if loc else msg)
    more = f" (and {len(exc.errors()) - 3} more)" if len(exc.errors()) > 3 else ""
    return "; ".join(parts) + more


@contextlib.contextmanager
def translate_errors() -> Iterator[None]:
    """Re-raise library errors as `ToolError` with their (already actionable) message."""
    try:
        yield
    except ToolError:
        raise
    except JaxonomyError as exc:
        raise ToolError(str(exc)) from exc
    except ValidationError as exc:
        raise ToolError(first_validation_error(exc)) from exc
    except (OverflowError, RecursionError, UnicodeError, MemoryError) as exc:
        raise ToolError(describe_unexpected(exc)) from exc
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        # Reached only for argument problems the library reports with builtin types.
        log.info("tool argument error: %r", exc)
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        raise ToolError(str(text)) from exc


def describe_unexpected(exc: BaseException, tool: str | None = None) -> str:
    """A first line saying what to change, for failures the library does not phrase itself."""
    where = f"{tool}: " if tool else ""
    text = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else type(exc).__name__
    if isinstance(exc, OverflowError):
        return (f"{where}a number is too large ({text}); use floats within +-1.8e308 and integers within "
                "+-9.2e18")
    if isinstance(exc, RecursionError):
        return f"{where}the input is nested too deeply to process; flatten the formula or the data"
    if isinstance(exc, UnicodeError):
        return (f"{where}a text could not be encoded ({text}); send valid Unicode (no lone surrogates such as "
                "\\ud800)")
    if isinstance(exc, MemoryError):
        return f"{where}the request needs more memory than the server has; use smaller arrays or fewer states"
    return (f"{where}the call failed ({type(exc).__name__}: {text}); check the arguments against the tool's "
            "description")
