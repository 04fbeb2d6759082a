"""list_blocks and describe_block: the block catalog, read from the blocks' own metadata."""

from __future__ import annotations

import ast
import difflib
from typing import Annotated, Any

from mcp.server.mcpserver import MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from jaxonomy.models.engine import BlockInfo
from jaxonomy.library.catalog import catalog
from jaxonomy.models.build import block_type as models_block_type

from ..fmu import describe_fmu_file, is_fmu_name
from ..schemas import BlockBrief, BlockDescription, BlockList, ParameterInfo, PortInfo
from ._common import READ_ONLY, ToolError, answer

__all__ = ["register", "mcp_blocks", "example_arguments"]


def mcp_blocks() -> dict[str, BlockInfo]:
    """The catalog without blocks that need Python code."""
    return {name: info for name, info in catalog().items() if info.mcp}


def example_arguments(info: BlockInfo) -> dict[str, Any] | None:
    """The block's Python example as add_block parameters (literals only, read with `ast.literal_eval`)."""
    try:
        call = ast.parse(info.example, mode="eval").body
        if not isinstance(call, ast.Call):
            return None
        names = [p.name for p in info.parameters]
        params = {names[i]: ast.literal_eval(a) for i, a in enumerate(call.args) if i < len(names)}
        params.update({k.arg: ast.literal_eval(k.value) for k in call.keywords if k.arg and k.arg != "name"})
        return params
    except (SyntaxError, ValueError, TypeError):
        return dict(info.example_args) or None


def _list_blocks(category: str | None, query: str | None) -> BlockList:
    blocks = mcp_blocks()
    categories = sorted({b.category for b in blocks.values()})
    if category:
        wanted = category.strip().lower()
        if wanted not in categories:
            close = difflib.get_close_matches(wanted, categories, n=2)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ToolError(f"no block category '{category}'{hint}; the categories are {', '.join(categories)}")
        blocks = {k: v for k, v in blocks.items() if v.category == wanted}
    if query:
        words = query.lower().split()
        blocks = {k: v for k, v in blocks.items()
                  if all(w in f"{v.name} {v.summary} {v.description} {v.category}".lower() for w in words)}
    if not category and not query:  # the whole catalog as a compact index (summaries: 16 kB)
        index: dict[str, list[str]] = {}
        for b in blocks.values():
            index.setdefault(b.category, []).append(b.name)
        return BlockList(count=len(blocks), index={c: sorted(index[c]) for c in sorted(index)},
                         categories=categories)
    briefs = [BlockBrief(name=b.name, category=b.category, summary=b.summary) for b in blocks.values()]
    return BlockList(count=len(briefs), blocks=briefs, categories=categories)


def _describe(block_type: str) -> BlockDescription:
    if is_fmu_name(block_type):  # an FMU file in the data directories: its parameters and variables
        return BlockDescription.model_validate(describe_fmu_file(block_type))
    try:
        info = models_block_type(block_type, allow_hidden=True)
    except Exception as exc:  # noqa: BLE001 - ModelSpecError with the closest usable names
        raise ToolError(str(exc)) from None
    if not info.mcp:
        raise ToolError(f"block type '{info.name}' needs Python code and is not available here; use ExpressionODE "
                        "or Expression for custom equations")
    params = [ParameterInfo(**p.to_dict()) for p in info.parameters]
    return BlockDescription(
        name=info.name, category=info.category, summary=info.summary, description=info.description,
        parameters=params,
        inputs=[PortInfo(name=p.name, description=p.description, shape=p.shape) for p in info.inputs],
        outputs=[PortInfo(name=p.name, description=p.description, shape=p.shape) for p in info.outputs],
        differentiable=info.differentiable, example=info.example, example_add_block=example_arguments(info),
    )


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def list_blocks(
        category: Annotated[str | None, Field(description="e.g. 'sources', 'control', 'dynamics'.")] = None,
        query: Annotated[str | None, Field(description="Words all in the name or description, e.g. 'transfer "
                                                       "function'.")] = None,
    ) -> Annotated[CallToolResult, BlockList]:
        """Start here. Without arguments: block type names by category; with category or query: each
        block's one-line summary. describe_block gives parameters and ports."""
        return answer(_list_blocks(category, query))

    @server.tool(annotations=READ_ONLY)
    async def describe_block(
        block_type: Annotated[str, Field(description="From list_blocks, e.g. 'PID'.")],
    ) -> Annotated[CallToolResult, BlockDescription]:
        """A block's parameters (type, default, unit, meaning), ports, and an example as add_block
        parameters and as Python."""
        return answer(_describe(block_type))
