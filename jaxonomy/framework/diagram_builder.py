"""`DiagramBuilder` and its errors under the module path of Jaxonomy 3.1.

The builder lives in `jaxonomy.framework.diagram`; this module re-exports it and
the errors it raises (all `StaticError`s).
"""

from __future__ import annotations

from .diagram import DiagramBuilder
from .errors import (
    AlgebraicLoopError,
    BuilderError,
    DisconnectedInputError,
    EmptyDiagramError,
    SystemNameNotUniqueError,
)

__all__ = [
    "DiagramBuilder",
    "BuilderError",
    "SystemNameNotUniqueError",
    "EmptyDiagramError",
    "DisconnectedInputError",
    "AlgebraicLoopError",
]
