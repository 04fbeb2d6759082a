"""FMU export; it lives in `jaxonomy.fmi.export` (see docs/fmi.md)."""

from __future__ import annotations

from ..fmi.export import FmuBuildError, build_fmu

__all__ = ["build_fmu", "FmuBuildError"]
