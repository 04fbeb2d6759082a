"""FMU import blocks; they live in `jaxonomy.fmi` (see docs/fmi.md)."""

from __future__ import annotations

from ..fmi.cosim import ModelicaFMU
from ..fmi.model_exchange import ModelicaFMUME

__all__ = ["ModelicaFMU", "ModelicaFMUME"]
