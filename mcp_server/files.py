"""Which files a request may read: the server's data directories, and nothing else.

Over MCP a block parameter that names a file (`DataSource.file_name`, an FMU path) is
untrusted input. The rule, for every path-taking block:

- files are read only from the configured data directories: none by default, added with
  `jaxonomy-mcp --data-dir DIR` (repeatable) or `JAXONOMY_MCP_DATA_DIRS=DIR1:DIR2`;
- a relative path is looked up in each data directory in turn; an absolute one must lie in one;
  a path with a `..` component is refused, and the *resolved* path (symlinks followed) must stay
  inside the directory, so a symlink cannot lead out;
- only regular files (no FIFO, device, socket or directory), up to `max_bytes`;
- the file is opened non-blocking and read under a time-out, so no request can hang the server;
- a refusal never says whether a path outside the directories exists.

Plain Python use (no server) is not affected: `jaxonomy.library.data_source.file_reader` is
unset there and DataSource reads any path the process can read.

For block authors (FMU paths and the like), the public entry points are

```python
from mcp_server.files import FilePolicy, resolve_data_path
path = resolve_data_path("plant.fmu", ["/srv/data"])   # a pathlib.Path inside /srv/data, or FileAccessError
data = FilePolicy(("/srv/data",)).read("table.csv")      # the bytes, checked and bounded
```
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import stat
import threading
from typing import Iterable, Iterator, Sequence

__all__ = ["FileAccessError", "FilePolicy", "resolve_data_path", "data_dirs_from_env", "installed"]

ENV_DATA_DIRS = "JAXONOMY_MCP_DATA_DIRS"


class FileAccessError(PermissionError):
    """A path a request may not read; the message says why and what to do."""


def data_dirs_from_env(environ: dict[str, str] | None = None) -> tuple[str, ...]:
    """The data directories named in `JAXONOMY_MCP_DATA_DIRS` (separated by os.pathsep)."""
    raw = (os.environ if environ is None else environ).get(ENV_DATA_DIRS, "")
    return tuple(p for p in raw.split(os.pathsep) if p.strip())


def _no_dirs_message(path: str) -> str:
    return (f"this server reads no files (requested {path!r}): pass the samples inline instead (DataSource "
            "data=[[t0, y0], [t1, y1], ...]), or start the server with --data-dir DIR "
            f"(or {ENV_DATA_DIRS}) and name a file in it")


def resolve_data_path(path: str | os.PathLike, data_dirs: Sequence[str | os.PathLike]) -> pathlib.Path:
    """The real path of `path` inside one of `data_dirs`, else `FileAccessError`.

    Relative paths are tried in each directory in order; an absolute path must lie inside one.
    A `..` component, a NUL byte, or a resolved path (symlinks followed) outside every
    directory is refused with the same message whether or not the file exists. A path inside
    that does not exist is reported as such (the data directories are the caller's to list).
    """
    text = os.fspath(path)
    if not isinstance(text, str) or not text.strip():
        raise FileAccessError("the file name is empty; name a file in the server's data directories")
    if "\x00" in text:
        raise FileAccessError("the file name contains a NUL byte; name a file in the server's data directories")
    if not data_dirs:
        raise FileAccessError(_no_dirs_message(text))
    candidate = pathlib.PurePath(text)
    if ".." in candidate.parts:
        raise FileAccessError(f"{text!r} contains '..'; name the file relative to a data directory "
                              f"({', '.join(map(str, data_dirs))})")
    roots = [pathlib.Path(os.path.realpath(d)) for d in data_dirs]
    tries = [candidate] if candidate.is_absolute() else [root / candidate for root in roots]
    missing_inside = False
    for attempt in tries:
        real = pathlib.Path(os.path.realpath(attempt))  # symlinks followed
        if not any(real == r or r in real.parents for r in roots):
            continue  # outside (or a symlink leading out): same answer whether it exists or not
        if real.exists():
            return real
        missing_inside = True
    where = ", ".join(map(str, roots))
    if missing_inside:
        raise FileAccessError(f"no file {text!r} in the data directories ({where}); list the folder or put the "
                              "file there")
    raise FileAccessError(f"{text!r} is outside the server's data directories ({where}); name a file inside one "
                          "of them")


@dataclasses.dataclass(frozen=True)
class FilePolicy:
    """What a request may read: `data_dirs`, regular files up to `max_bytes`, read within `timeout_s`."""

    data_dirs: tuple[str, ...] = ()
    max_bytes: int = 16 * 2**20
    timeout_s: float = 10.0

    @classmethod
    def from_env(cls, extra_dirs: Iterable[str] = (), max_bytes: int | None = None,
                 timeout_s: float | None = None) -> "FilePolicy":
        dirs = tuple(dict.fromkeys([*data_dirs_from_env(), *extra_dirs]))
        kwargs = {}
        if max_bytes is not None:
            kwargs["max_bytes"] = int(max_bytes)
        if timeout_s is not None:
            kwargs["timeout_s"] = float(timeout_s)
        return cls(dirs, **kwargs)

    def resolve(self, path: str | os.PathLike) -> pathlib.Path:
        return resolve_data_path(path, self.data_dirs)

    def read(self, path: str | os.PathLike) -> bytes:
        """The bytes of `path` if the policy allows it, else `FileAccessError` (an OSError)."""
        real = self.resolve(path)
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(real, flags)  # non-blocking: a FIFO swapped in cannot block the open
        except OSError as exc:
            raise FileAccessError(f"{os.fspath(path)!r} could not be opened ({exc.strerror})") from None
        try:
            info = os.fstat(fd)  # the file actually opened, not the name checked above
            if not stat.S_ISREG(info.st_mode):
                raise FileAccessError(f"{os.fspath(path)!r} is not a regular file (a FIFO, device or directory); "
                                      "name a data file")
            if info.st_size > self.max_bytes:
                raise FileAccessError(f"{os.fspath(path)!r} is {info.st_size / 2**20:.1f} MB; the server reads "
                                      f"files up to {self.max_bytes / 2**20:g} MB (JAXONOMY_MCP_MAX_DATA_FILE_MB)")
            return _read_bounded(fd, os.fspath(path), self.max_bytes, self.timeout_s)
        finally:
            os.close(fd)


def _read_bounded(fd: int, name: str, max_bytes: int, timeout_s: float) -> bytes:
    """Read `fd` to its end in a helper thread, refusing more than `max_bytes` or more than `timeout_s`."""
    chunks: list[bytes] = []
    outcome: dict[str, BaseException] = {}

    def pull() -> None:
        total = 0
        try:
            while True:
                chunk = os.read(fd, 1 << 20)
                if not chunk:
                    return
                total += len(chunk)
                if total > max_bytes:
                    outcome["error"] = FileAccessError(f"{name!r} grew past {max_bytes / 2**20:g} MB while being "
                                                       "read; the server reads files up to that size")
                    return
                chunks.append(chunk)
        except OSError as exc:
            outcome["error"] = FileAccessError(f"{name!r} could not be read ({exc.strerror})")

    reader = threading.Thread(target=pull, name="jaxonomy-data-read", daemon=True)
    reader.start()
    reader.join(timeout_s)
    if reader.is_alive():
        raise FileAccessError(f"reading {name!r} took longer than {timeout_s:g} s; put the file on a local disk")
    if "error" in outcome:
        raise outcome["error"]
    return b"".join(chunks)


@contextlib.contextmanager
def installed(policy: FilePolicy) -> Iterator[None]:
    """Within this block (and threads started from it with anyio), DataSource reads through `policy`."""
    from jaxonomy.library.data_source import file_reader

    token = file_reader.set(policy.read)
    try:
        yield
    finally:
        file_reader.reset(token)
