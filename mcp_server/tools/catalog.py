"""list_blocks and describe_block: the block catalog, read from the blocks' own metadata."""

from __future__ import annotations

import ast
import difflib
from typing import Annotated, Any

from mcp.server.mcpserver import MCPServer
from mcp.types import CallToolResult
from pydantic import Field

from jaxonomy.framework.metadata import BlockInfo
from jaxonomy.library.catalog import catalog, get_block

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
    briefs = [BlockBrief(name=b.name, category=b.category, summary=b.summary) for b in blocks.values()]
    return BlockList(count=len(briefs), blocks=briefs, categories=categories)


def _describe(block_type: str) -> BlockDescription:
    try:
        info = get_block(block_type)
    except Exception as exc:  # noqa: BLE001 - BuildError with the closest names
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
        category: Annotated[str | None, Field(description="Only blocks of this category, e.g. 'sources', "
                                                          "'control', 'dynamics'.")] = None,
        query: Annotated[str | None, Field(description="Words that must all appear in the block's name or "
                                                       "description, e.g. 'transfer function'.")] = None,
    ) -> Annotated[CallToolResult, BlockList]:
        """List the library blocks (name, category, one-line summary). Start here to find block types for
        add_block; describe_block gives a block's parameters and ports."""
        return answer(_list_blocks(category, query))

    @server.tool(annotations=READ_ONLY)
    async def describe_block(
        block_type: Annotated[str, Field(description="Block type name from list_blocks, e.g. 'PID'.")],
    ) -> Annotated[CallToolResult, BlockDescription]:
        """A block's parameters (type, default, unit, meaning), input and output ports, and an example
        (as a Python call and as add_block parameters)."""
        return answer(_describe(block_type))
