"""The slave class inside exported FMUs; it lives in `jaxonomy.fmi.slave` (needs pythonfmu)."""

from __future__ import annotations

from ..fmi.slave import JaxonomyDiagramSlave

__all__ = ["JaxonomyDiagramSlave"]
