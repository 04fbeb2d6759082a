"""One live FMU instance on the host: typed get/set, logging, life cycle.

`HostFmu` wraps fmpy's FMI 2 / FMI 3 classes behind one interface for both
versions and both interface types. The FMU's log messages go to a bounded
list (`log`), never to stdout (stdout belongs to MCP); they are appended to
the message of every `BlockRuntimeError` raised from a failed FMI call. The
instance is freed (and the extraction directory removed) when the `HostFmu`
is garbage-collected or `close()`d, and after a failed call.
"""

from __future__ import annotations

import collections
import dataclasses
import weakref
from typing import Any, Sequence

import numpy as np

from ..framework.errors import BlockInitializationError, BlockRuntimeError
from .archive import FmuArchive

__all__ = ["FmuVariable", "HostFmu", "variables_of"]

# FMI type -> (numpy dtype, getter/setter suffix) per FMI version. String, Binary
# and Clock variables have no array counterpart and are not mapped to ports.
_FMI2 = {"Real": (np.float64, "Real"), "Integer": (np.int32, "Integer"),
         "Enumeration": (np.int32, "Integer"), "Boolean": (np.bool_, "Boolean")}
_FMI3 = {"Float64": (np.float64, "Float64"), "Float32": (np.float32, "Float32"),
         "Int8": (np.int8, "Int8"), "UInt8": (np.uint8, "UInt8"), "Int16": (np.int16, "Int16"),
         "UInt16": (np.uint16, "UInt16"), "Int32": (np.int32, "Int32"), "UInt32": (np.uint32, "UInt32"),
         "Int64": (np.int64, "Int64"), "UInt64": (np.uint64, "UInt64"), "Boolean": (np.bool_, "Boolean"),
         "Enumeration": (np.int64, "Int64")}
_LOG_LIMIT = 200
_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


@dataclasses.dataclass(frozen=True)
class FmuVariable:
    """An FMU variable mapped to an array: `name`, `value_reference`, FMI `type`,
    numpy `dtype`, `shape`, `causality`, `variability` and `start` (an array or None)."""

    name: str
    value_reference: int
    type: str
    dtype: Any
    shape: tuple
    causality: str
    variability: str | None
    start: Any
    accessor: str
    description: str | None = None
    unit: str | None = None

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.shape else 1


def _parse_start(raw: Any, dtype, shape: tuple):
    if raw is None:
        return None
    if isinstance(raw, str):
        parts = raw.split()
        if dtype == np.bool_:
            vals = [p.lower() in ("true", "1") for p in parts]
        else:
            vals = [float(p) if np.issubdtype(dtype, np.floating) else int(float(p)) for p in parts]
    else:
        vals = np.atleast_1d(np.asarray(raw)).tolist()
    arr = np.asarray(vals, dtype=dtype)
    return arr.reshape(shape) if shape else arr.reshape(())


def variables_of(md: Any) -> tuple[dict[str, FmuVariable], list[str]]:
    """Mapped variables by name, and the names skipped (String, Binary, Clock)."""
    table = _FMI2 if md.fmiVersion == "2.0" else _FMI3
    out, skipped = {}, []
    for v in md.modelVariables:
        if v.type not in table:
            skipped.append(v.name)
            continue
        dtype, accessor = table[v.type]
        shape = tuple(int(s) for s in (v.shape or ()))
        unit = getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
        out[v.name] = FmuVariable(v.name, int(v.valueReference), v.type, dtype, shape, v.causality,
                                  v.variability, _parse_start(v.start, dtype, shape), accessor,
                                  v.description, unit)
    return out, skipped


class _Group:
    """Variables read or written with one FMI call per accessor."""

    def __init__(self, variables: Sequence[FmuVariable]):
        self.variables = list(variables)
        by: dict[str, list[int]] = collections.defaultdict(list)
        for i, v in enumerate(self.variables):
            by[v.accessor].append(i)
        self.calls = []
        for accessor, idx in by.items():
            vrs = [self.variables[i].value_reference for i in idx]
            sizes = [self.variables[i].size for i in idx]
            self.calls.append((accessor, idx, vrs, sizes, int(sum(sizes))))


def _release(fmu, flags: dict, archive: FmuArchive, callbacks: Any = None) -> None:
    """Free the instance and the library, then remove the extracted files. Never raises."""
    try:
        if flags.get("instantiated"):
            if flags.get("initialized"):
                try:
                    fmu.terminate()
                except Exception:
                    pass
            fmu.freeInstance()
    except Exception:
        pass
    flags["instantiated"] = flags["initialized"] = False
    try:
        fmu.freeLibrary()
    except Exception:
        pass
    archive.close()


class HostFmu:
    """A live FMU instance of `archive` (co-simulation or model exchange)."""

    def __init__(self, archive: FmuArchive, owner: str):
        from fmpy import fmi2, fmi3

        self.archive, self.owner = archive, owner
        md = archive.model_description
        self.version = "2.0" if md.fmiVersion == "2.0" else "3.0"
        self.cosim = archive.fmi_type == "CoSimulation"
        self.log: collections.deque = collections.deque(maxlen=_LOG_LIMIT)
        cls = {("2.0", True): fmi2.FMU2Slave, ("2.0", False): fmi2.FMU2Model,
               ("3.0", True): fmi3.FMU3Slave, ("3.0", False): fmi3.FMU3Model}[(self.version, self.cosim)]
        try:
            self.fmu = cls(guid=md.guid, unzipDirectory=archive.unzip_dir, modelIdentifier=archive.model_identifier,
                           instanceName=owner.replace("'", ""))
        except Exception as exc:
            archive.close()
            raise BlockInitializationError(f"{owner}: loading the FMU's binary failed: {exc}") from None
        self._flags = {"instantiated": False, "initialized": False}
        log = self.log  # the callbacks must not hold `self` (that would keep it alive)

        if self.version == "2.0":
            def logger(env, instance, status, category, message):
                log.append(f"[{_label(status)}] {_text(category)}: {_text(message)}")

            self._callbacks = fmi2.fmi2CallbackFunctions()
            self._callbacks.logger = fmi2.fmi2CallbackLoggerTYPE(logger)
            self._callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
            self._callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
            from ctypes import byref

            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(self._callbacks))
        else:
            def logger(env, status, category, message):
                log.append(f"[{_label(status)}] {_text(category)}: {_text(message)}")

            self._log_message = logger
        # The finalizer holds the callbacks too: the FMU may log while it is freed.
        self._finalizer = weakref.finalize(self, _release, self.fmu, self._flags, archive,
                                           getattr(self, "_callbacks", None))

    # -- life cycle -------------------------------------------------------------
    def instantiate(self) -> None:
        """Instantiate, or reset a live instance (then it is as new)."""
        if self._flags["instantiated"]:
            self.call("reset")
            self._flags["initialized"] = False
            return
        try:
            if self.version == "2.0":
                self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
            else:
                self.fmu.instantiate(loggingOn=True, logMessage=self._log_message)
        except Exception as exc:
            raise self.error("instantiating the FMU", exc) from None
        self._flags["instantiated"] = True

    def enter_initialization(self, t0: float, tolerance: float | None = None) -> None:
        if self.version == "2.0":
            self.call("setupExperiment", tolerance=tolerance, startTime=t0)
            self.call("enterInitializationMode")
        else:
            self.call("enterInitializationMode", tolerance=tolerance, startTime=t0)

    def exit_initialization(self) -> None:
        self.call("exitInitializationMode")
        self._flags["initialized"] = True

    def close(self) -> None:
        """Free the instance and remove the extracted files (also done on GC)."""
        self._finalizer()

    def free_after_error(self) -> None:
        """Free the instance after a failed call; the next run instantiates afresh."""
        fmu, flags = self.fmu, self._flags
        try:
            if flags["instantiated"]:
                fmu.freeInstance()
        except Exception:
            pass
        flags["instantiated"] = flags["initialized"] = False

    # -- calls ------------------------------------------------------------------
    def call(self, method: str, *args, **kwargs):
        try:
            return getattr(self.fmu, method)(*args, **kwargs)
        except Exception as exc:
            err = self.error(f"FMI call {method}", exc)
            self.free_after_error()
            raise err from None

    def error(self, what: str, exc: BaseException) -> BlockRuntimeError:
        return BlockRuntimeError(f"{self.owner}: {what} failed ({exc}){self.log_text()}")

    def log_text(self) -> str:
        if not self.log:
            return ""
        return "; the FMU's log says:\n  " + "\n  ".join(self.log)

    def group(self, variables: Sequence[FmuVariable]) -> _Group:
        return _Group(variables)

    def get(self, group: _Group) -> list[np.ndarray]:
        out: list[Any] = [None] * len(group.variables)
        for accessor, idx, vrs, sizes, total in group.calls:
            if self.version == "2.0":
                values = self.call("get" + accessor, vrs)
            else:
                values = self.call("get" + accessor, vrs, total)
            pos = 0
            for i, n in zip(idx, sizes):
                v = group.variables[i]
                out[i] = np.asarray(values[pos:pos + n], dtype=v.dtype).reshape(v.shape)
                pos += n
        return out

    def set(self, group: _Group, values: Sequence[Any]) -> None:
        for accessor, idx, vrs, sizes, total in group.calls:
            flat: list = []
            for i in idx:
                v = group.variables[i]
                arr = np.asarray(values[i]).reshape(-1)
                if v.dtype == np.bool_:
                    flat.extend(bool(a) for a in arr)
                elif np.issubdtype(v.dtype, np.floating):
                    flat.extend(float(a) for a in arr)
                else:
                    flat.extend(int(a) for a in arr)
            self.call("set" + accessor, vrs, flat)


def _label(status: int) -> str:
    return _STATUS[status] if 0 <= status < len(_STATUS) else str(status)


def _text(b: Any) -> str:
    if isinstance(b, bytes):
        return b.decode("utf-8", "replace")
    return "" if b is None else str(b)
