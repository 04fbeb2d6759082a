"""The block catalog: every public library block and its metadata.

Built from the `__block_info__` each block class declares (see
`jaxonomy.framework.metadata`); there is no hand-kept list.
"""

from __future__ import annotations

import difflib
import functools

from ..framework.errors import BuildError
from ..framework.metadata import BlockInfo, get_block_info

__all__ = ["catalog", "get_block", "block_names", "categories"]


@functools.lru_cache(maxsize=1)
def _collect() -> dict[str, BlockInfo]:
    from .. import library

    found: dict[str, BlockInfo] = {}
    for name in library.__all__:
        obj = getattr(library, name)
        info = get_block_info(obj) if isinstance(obj, type) else None
        if info is not None:
            found[info.name] = info
    return dict(sorted(found.items()))


def catalog(category: str | None = None) -> dict[str, BlockInfo]:
    """`{block name: BlockInfo}`, optionally for one category."""
    blocks = _collect()
    if category is None:
        return dict(blocks)
    return {k: v for k, v in blocks.items() if v.category == category}


def categories() -> list[str]:
    return sorted({info.category for info in _collect().values()})


def block_names() -> list[str]:
    return list(_collect())


def get_block(name: str) -> BlockInfo:
    """The `BlockInfo` of block `name`; the error lists the closest names."""
    blocks = _collect()
    if name in blocks:
        return blocks[name]
    lowered = {k.lower(): k for k in blocks}
    if name.lower() in lowered:
        return blocks[lowered[name.lower()]]
    close = difflib.get_close_matches(name, list(blocks), n=5, cutoff=0.5)
    hint = f"; closest: {', '.join(close)}" if close else ""
    raise BuildError(f"unknown block type '{name}'{hint}. list_blocks() shows every block")
