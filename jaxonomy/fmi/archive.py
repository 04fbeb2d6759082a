"""Opening an FMU: checks with clear errors, extraction, and clean-up.

`open_fmu(path, fmi_type, owner)` reads the model description, checks that the
FMU provides the requested interface type and a binary for this platform,
and extracts it into a temporary directory that is removed when the returned
`FmuArchive` is garbage-collected (or `close()`d).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
import weakref
import zipfile
from typing import Any

from ..framework.errors import BlockInitializationError

__all__ = ["FmuArchive", "open_fmu", "require_fmpy", "FMI_TYPES"]

FMI_TYPES = ("CoSimulation", "ModelExchange")


def require_fmpy():
    """The `fmpy` module, or an error saying how to install it."""
    try:
        import fmpy  # noqa: F401
    except ImportError:
        raise BlockInitializationError(
            "FMU import needs the 'fmpy' package, which is not installed; "
            "install it with: pip install 'jaxonomy[fmi]'"
        ) from None
    return fmpy


@dataclasses.dataclass
class FmuArchive:
    """An extracted FMU: its model description, interface type and directory."""

    path: str
    model_description: Any
    fmi_type: str
    unzip_dir: str
    _finalizer: Any = dataclasses.field(default=None, repr=False)

    @property
    def fmi_version(self) -> str:
        return self.model_description.fmiVersion

    @property
    def interface(self) -> Any:
        md = self.model_description
        return md.coSimulation if self.fmi_type == "CoSimulation" else md.modelExchange

    @property
    def model_identifier(self) -> str:
        return self.interface.modelIdentifier

    def close(self) -> None:
        if self._finalizer is not None:
            self._finalizer()


def _platform_binaries(names: list[str]) -> list[str]:
    platforms = set()
    for n in names:
        parts = n.split("/")
        if len(parts) >= 3 and parts[0] == "binaries" and parts[1]:
            platforms.add(parts[1])
    return sorted(platforms)


def open_fmu(path: str, fmi_type: str, owner: str) -> FmuArchive:
    """Check and extract the FMU at `path` for `fmi_type` ("CoSimulation" or
    "ModelExchange"). `owner` names the block in error messages.

    Raises `BlockInitializationError` for a missing file, a file that is not an
    FMU, an FMI version other than 2.0/3.0, a missing interface type and a
    missing binary for this platform; each message says what to do.
    """
    fmpy = require_fmpy()
    from fmpy import platform as fmi2_platform
    from fmpy import platform_tuple as fmi3_platform

    path = os.fspath(path)
    from ..library.data_source import file_reader  # here: the library imports this package

    reader = file_reader.get()
    if reader is not None:
        # A file policy is in force (the MCP server: its data directories only, bounded size and read time):
        # the FMU's bytes come through it, into a private copy that is opened from here on.
        try:
            data = reader(path)
        except OSError as exc:
            raise BlockInitializationError(f"{owner}: file_name={path!r}: {exc}") from None
        fd, copy = tempfile.mkstemp(prefix="jaxonomy_fmu_", suffix=".fmu")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            archive = _open_checked(fmpy, copy, fmi_type, owner, fmi2_platform, fmi3_platform, shown=path)
        finally:
            os.unlink(copy)
        archive.path = path
        return archive
    return _open_checked(fmpy, path, fmi_type, owner, fmi2_platform, fmi3_platform)


def _open_checked(fmpy, path: str, fmi_type: str, owner: str, fmi2_platform: str, fmi3_platform: str,
                  shown: str | None = None) -> FmuArchive:
    shown = path if shown is None else shown
    if not os.path.exists(path):
        raise BlockInitializationError(f"{owner}: FMU file '{shown}' does not exist; check the path")
    if os.path.isdir(path):
        raise BlockInitializationError(f"{owner}: '{shown}' is a directory, not an .fmu file; give the .fmu archive")
    if not zipfile.is_zipfile(path):
        raise BlockInitializationError(f"{owner}: '{shown}' is not an FMU (not a zip archive); "
                                       "give an .fmu file exported by an FMI 2.0 or 3.0 tool")
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    if "modelDescription.xml" not in names:
        raise BlockInitializationError(f"{owner}: '{shown}' is a zip archive without modelDescription.xml, so it "
                                       "is not an FMU; give an .fmu file exported by an FMI 2.0 or 3.0 tool")
    try:
        md = fmpy.read_model_description(path, validate=False)
    except Exception as exc:
        raise BlockInitializationError(f"{owner}: the model description of '{shown}' could not be read ({exc}); "
                                       "the FMU is damaged or not FMI 2.0/3.0") from None
    if md.fmiVersion not in ("2.0", "3.0") and not str(md.fmiVersion).startswith("3."):
        raise BlockInitializationError(f"{owner}: '{shown}' is an FMI {md.fmiVersion} FMU; only FMI 2.0 and 3.0 are "
                                       "supported; export it again as FMI 2.0 or 3.0")
    if fmi_type not in FMI_TYPES:
        raise BlockInitializationError(f"{owner}: fmi_type={fmi_type!r} is not one of {FMI_TYPES}")
    provided = [t for t, part in (("CoSimulation", md.coSimulation), ("ModelExchange", md.modelExchange))
                if part is not None]
    if fmi_type not in provided:
        other = {"CoSimulation": "ModelicaFMUME (model exchange)",
                 "ModelExchange": "ModelicaFMU (co-simulation)"}[fmi_type]
        if provided:
            what = f"it provides only {' and '.join(provided)}; use {other}"
        else:
            what = "it provides neither co-simulation nor model exchange (a scheduled-execution FMU is not supported)"
        raise BlockInitializationError(f"{owner}: FMU '{os.path.basename(shown)}' (FMI {md.fmiVersion}) does not "
                                       f"provide {fmi_type}; {what}")
    platform = fmi2_platform if md.fmiVersion == "2.0" else fmi3_platform
    identifier = (md.coSimulation if fmi_type == "CoSimulation" else md.modelExchange).modelIdentifier
    platforms = _platform_binaries(names)
    if platform not in platforms:
        has = (f"has binaries for {', '.join(platforms)} only" if platforms else "has no binaries at all")
        raise BlockInitializationError(
            f"{owner}: FMU '{os.path.basename(shown)}' {has}, none for this platform ({platform}); "
            f"export it for {platform} (or compile its sources) and load that file")
    unzip_dir = tempfile.mkdtemp(prefix="jaxonomy_fmu_")
    try:
        fmpy.extract(path, unzip_dir)
    except Exception as exc:
        shutil.rmtree(unzip_dir, ignore_errors=True)
        raise BlockInitializationError(f"{owner}: extracting '{shown}' failed: {exc}") from None
    lib = os.path.join(unzip_dir, "binaries", platform, identifier + (".dll" if os.name == "nt" else ".so"))
    if os.name != "nt" and not os.path.exists(lib):
        shutil.rmtree(unzip_dir, ignore_errors=True)
        raise BlockInitializationError(
            f"{owner}: FMU '{os.path.basename(shown)}' has no binary '{identifier}.so' for {platform}; "
            "export it for this platform and load that file")
    archive = FmuArchive(path, md, fmi_type, unzip_dir)
    archive._finalizer = weakref.finalize(archive, shutil.rmtree, unzip_dir, True)
    return archive
