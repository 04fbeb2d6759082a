"""Allocation budgets: refuse an array that grows with a parameter before it is made.

Blocks whose memory grows with a parameter (a delay's history, a shift register's depth, a
network's width) call `check_elements` with the number of array elements the parameter
implies, before allocating them. Above the budget they raise a `ParameterError` naming the
parameter, the size and what to do, instead of exhausting memory or tripping an XLA abort.

The budget is `element_budget` (a context variable): 2**28 elements (2 GiB of float64) for
plain Python use; the MCP server lowers it to each session's memory budget for the calls it
serves.

```python
from jaxonomy.framework.allocation import element_budget, check_elements
token = element_budget.set(1_000_000)
```
"""

from __future__ import annotations

import contextvars
from typing import Any

from .errors import block_error

__all__ = ["element_budget", "check_elements", "DEFAULT_ELEMENTS"]

DEFAULT_ELEMENTS = 2**28

element_budget: contextvars.ContextVar[int] = contextvars.ContextVar("jaxonomy_element_budget",
                                                                     default=DEFAULT_ELEMENTS)


def check_elements(block: Any, what: str, elements: float, advice: str) -> None:
    """Raise a ParameterError for `block` when `elements` (float64 values) exceed the budget.

    `what` names the parameter(s) (e.g. "n_steps=1000000000"), `advice` says what to change."""
    limit = element_budget.get()
    if elements > limit:
        raise block_error(block, f"{what} needs {elements:,.0f} array elements ({elements * 8 / 2**20:,.0f} MB); the "
                                 f"limit here is {limit:,} ({limit * 8 / 2**20:,.0f} MB). {advice}")
