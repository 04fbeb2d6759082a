"""What every tool argument must be, checked before a tool runs: text that is valid Unicode and
integers that fit in 64 bits.

Both failures used to surface deep inside a tool as a bare crash: a lone surrogate (``"\\ud800"``)
cannot be written back as UTF-8 (an export, a plot title, the answer itself), and an integer such
as ``9223372036854775808`` overflows when a block turns it into an int64 array. The stdio
transport refuses lone surrogates on the wire (mcp_server/transport.py); this check covers every
transport, the in-memory client included, and names the argument.

```python
check_arguments("add_block", {"parameters": {"off_value": 2**63}})
# ToolError: add_block: parameters.off_value = 9223372036854775808 is outside the 64-bit integer range ...
```
"""

from __future__ import annotations

from typing import Any

from .errors import ToolError

__all__ = ["check_arguments", "MAX_INTEGER"]

MAX_INTEGER = 2**63 - 1


def _where(path: tuple) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "the arguments"


def _integer_text(value: int) -> str:
    digits = str(abs(value)) if abs(value).bit_length() < 4000 else None
    if digits is None or len(digits) > 30:
        sign = "-" if value < 0 else ""
        return f"{sign}{digits[:6]}...({len(digits)} digits)" if digits else f"an integer of {value.bit_length()} bits"
    return str(value)


def _surrogate(text: str) -> int | None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        return exc.start
    return None


def check_arguments(tool: str, arguments: Any) -> None:
    """Raise `ToolError` naming an argument that holds a lone surrogate or an integer beyond
    +-(2**63 - 1); return for anything else. Iterative, so no nesting depth can recurse too deeply."""
    stack: list[tuple[Any, tuple]] = [(arguments, ())]
    while stack:
        value, path = stack.pop()
        if isinstance(value, str):
            position = _surrogate(value)
            if position is not None:
                raise ToolError(f"{tool}: {_where(path)} holds a lone surrogate (U+{ord(value[position]):04X} at "
                                f"position {position}), which is not valid Unicode text; remove it or send the "
                                "character it was meant to be")
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int):
            if abs(value) > MAX_INTEGER:
                try:
                    hint = f"; if you mean a large number, write it as a float ({float(value):.6g})"
                except OverflowError:
                    hint = "; numbers must also stay within +-1.8e308"
                raise ToolError(f"{tool}: {_where(path)} = {_integer_text(value)} is outside the 64-bit integer "
                                f"range (at most {MAX_INTEGER} in magnitude){hint}")
        elif isinstance(value, dict):
            for key, item in value.items():
                if isinstance(key, str) and _surrogate(key) is not None:
                    raise ToolError(f"{tool}: a key in {_where(path)} holds a lone surrogate, which is not valid "
                                    "Unicode text; remove it")
                stack.append((item, path + (key,)))
        elif isinstance(value, (list, tuple)):
            for k, item in enumerate(value):
                kind = type(item)
                if kind is float or item is None or kind is bool or (
                        kind is int and -MAX_INTEGER <= item <= MAX_INTEGER):
                    continue  # the common case, arrays of numbers: no path is built for them
                stack.append((item, path + (k,)))
