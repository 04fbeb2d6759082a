"""Logging for the package: the `jaxonomy` logger and helpers to route it.

Every module logs to a child of the `jaxonomy` logger (`jaxonomy.simulation`,
`jaxonomy.mcp`, ...). On import, the environment sets levels: `LOG_LEVEL`
(the `jaxonomy` logger, e.g. `DEBUG`) and `LOG_LEVELS` (comma-separated
`pkg=LEVEL` pairs, e.g. `simulation=DEBUG,mcp=WARNING`). Nothing is printed
unless a handler is set; the helpers below set one:

```python
import logging as std_logging

from jaxonomy import logging

logging.set_stream_handler()                 # to stderr
logging.set_log_level("DEBUG", pkg="simulation")
with logging.scope_logging("WARNING"):       # a level for one block of code
    logging.logger.info("not shown")
logging.logger.debug("%s", "shown", **logging.logdata(block="plant"))
logging.unset_stream_handler()
assert logging.logger.level == std_logging.NOTSET
```
"""

from __future__ import annotations

import contextlib
import logging as _logging
import os
import sys
from typing import IO, Any, Iterator

__all__ = ["logger", "set_file_handler", "set_stream_handler", "unset_stream_handler", "unset_file_handler",
           "set_log_level", "scope_logging", "logdata"]

logger = _logging.getLogger("jaxonomy")

_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
_handlers: dict[str, _logging.Handler] = {}


def _child(pkg: str | None) -> _logging.Logger:
    if not pkg or pkg == "jaxonomy":
        return logger
    return _logging.getLogger(pkg if pkg.startswith("jaxonomy.") else f"jaxonomy.{pkg}")


def _level(level: int | str) -> int:
    if isinstance(level, str):
        value = _logging.getLevelName(level.upper())
        if not isinstance(value, int):
            raise ValueError(f"unknown log level {level!r}; use DEBUG, INFO, WARNING, ERROR or CRITICAL")
        return value
    return int(level)


def _install(kind: str, handler: _logging.Handler, formatter: _logging.Formatter | None) -> _logging.Handler:
    handler.setFormatter(formatter or _logging.Formatter(_FORMAT))
    old = _handlers.pop(kind, None)
    if old is not None:
        logger.removeHandler(old)
        old.close()
    _handlers[kind] = handler
    logger.addHandler(handler)
    return handler


def set_file_handler(file: str | os.PathLike, formatter: _logging.Formatter | None = None) -> _logging.Handler:
    """Write the `jaxonomy` logs to `file` (appending); replaces a file handler set before."""
    return _install("file", _logging.FileHandler(os.fspath(file)), formatter)


def unset_file_handler() -> None:
    """Remove the handler `set_file_handler` installed (if any)."""
    old = _handlers.pop("file", None)
    if old is not None:
        logger.removeHandler(old)
        old.close()


def set_stream_handler(stream: IO[str] | None = None, formatter: _logging.Formatter | None = None
                       ) -> _logging.Handler:
    """Write the `jaxonomy` logs to `stream` (default stderr); replaces a stream handler set before."""
    return _install("stream", _logging.StreamHandler(stream or sys.stderr), formatter)


def unset_stream_handler() -> None:
    """Remove the handler `set_stream_handler` installed (if any)."""
    old = _handlers.pop("stream", None)
    if old is not None:
        logger.removeHandler(old)


def set_log_level(level: int | str, pkg: str | None = None) -> None:
    """Set the level of the `jaxonomy` logger, or of `jaxonomy.<pkg>` (e.g. pkg="simulation")."""
    _child(pkg).setLevel(_level(level))


@contextlib.contextmanager
def scope_logging(level: int | str, pkg: str | None = None) -> Iterator[_logging.Logger]:
    """A level for the duration of a `with` block; the previous level comes back after it."""
    target = _child(pkg)
    previous = target.level
    target.setLevel(_level(level))
    try:
        yield target
    finally:
        target.setLevel(previous)


def logdata(**data: Any) -> dict:
    """Keyword arguments for a logging call that attach `data` to the record
    (`record.jaxonomy_data`): `logger.debug("step", **logdata(t=0.1))`."""
    return {"extra": {"jaxonomy_data": data}}


def _configure_from_environment() -> None:
    if os.environ.get("LOG_LEVEL"):
        set_log_level(os.environ["LOG_LEVEL"])
    for item in filter(None, (p.strip() for p in os.environ.get("LOG_LEVELS", "").split(","))):
        pkg, sep, level = item.partition("=")
        if not sep:
            raise ValueError(f"LOG_LEVELS entry {item!r} must be pkg=LEVEL (e.g. simulation=DEBUG)")
        set_log_level(level.strip(), pkg.strip())


_configure_from_environment()
