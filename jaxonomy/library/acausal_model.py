"""The acausal network block, re-exported for the catalog (it lives in `jaxonomy.acausal.spec`)."""

from __future__ import annotations

from ..acausal.spec import AcausalModel

__all__ = ["AcausalModel"]
