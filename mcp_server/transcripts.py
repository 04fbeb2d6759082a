"""Scripted sessions (JSONL transcripts) and their replay against a client.

A transcript is one JSON object per line. The first line may be a header
`{"title": ..., "description": ...}`; every other line is a step:

```json
{"tool": "simulate", "arguments": {"model_id": "$model"}, "note": "step response",
 "save": {"run": ["run_id"]},
 "expect": [{"path": ["signals", "plant.out_0", "final"], "approx": 1.0, "rel": 0.02},
            {"image": true}]}
```
- `"$name"` in arguments (anywhere, also inside lists) is replaced by a value
  saved earlier; `save` maps a name to a path into the structured answer.
- `expect` checks, each on the value at `path` (a list of keys and indices):
  `equals`, `approx` (with `rel` or `abs`), `less`, `greater`, `contains`
  (text), `excludes` (a value, e.g. a model_id, absent from the JSON), `length`,
  `exists`; expected values may be `"$name"` too; and without a path: `{"error": "text"}` (the
  call must fail with that text in the first line), `{"image": true}`,
  `{"max_text_bytes": n}`. A step without an `error` check must succeed.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any, Awaitable, Callable

__all__ = ["Transcript", "StepOutcome", "load_transcript", "replay", "TRANSCRIPTS_DIR", "bundled_transcripts"]

TRANSCRIPTS_DIR = pathlib.Path(__file__).resolve().parents[1] / "transcripts"


@dataclasses.dataclass
class Transcript:
    name: str
    title: str
    description: str
    steps: list[dict]


@dataclasses.dataclass
class StepOutcome:
    index: int
    tool: str
    note: str
    is_error: bool
    text: str
    structured: Any
    images: list[bytes]
    failures: list[str]


def load_transcript(path: str | pathlib.Path) -> Transcript:
    path = pathlib.Path(path)
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    header = lines[0] if lines and "tool" not in lines[0] else {}
    steps = lines[1:] if header else lines
    return Transcript(path.stem, header.get("title", path.stem), header.get("description", ""), steps)


def bundled_transcripts() -> list[pathlib.Path]:
    return sorted(TRANSCRIPTS_DIR.glob("*.jsonl"))


def _substitute(value: Any, saved: dict[str, Any]) -> Any:
    if isinstance(value, str) and value.startswith("$") and value[1:] in saved:
        return saved[value[1:]]
    if isinstance(value, list):
        return [_substitute(v, saved) for v in value]
    if isinstance(value, dict):
        return {k: _substitute(v, saved) for k, v in value.items()}
    return value


def _get(data: Any, path: list) -> Any:
    for key in path:
        if isinstance(data, list):
            data = data[int(key)]
        elif isinstance(data, dict):
            if key not in data:
                raise KeyError(f"no key {key!r} (keys: {list(data)[:12]})")
            data = data[key]
        else:
            raise KeyError(f"cannot index {type(data).__name__} with {key!r}")
    return data


def _check(expect: dict, outcome: StepOutcome) -> str | None:
    if "error" in expect:
        first = outcome.text.splitlines()[0] if outcome.text else ""
        if not outcome.is_error:
            return f"expected an error containing {expect['error']!r}, but the call succeeded"
        return None if expect["error"] in first else f"error {first!r} does not contain {expect['error']!r}"
    if "image" in expect:
        return None if bool(outcome.images) == bool(expect["image"]) else f"image present: {bool(outcome.images)}"
    if "max_text_bytes" in expect:
        n = len(outcome.text.encode())
        return None if n <= expect["max_text_bytes"] else f"answer is {n} bytes > {expect['max_text_bytes']}"
    path = expect.get("path", [])
    try:
        value = _get(outcome.structured, path)
    except (KeyError, IndexError, ValueError) as exc:
        return f"path {path}: {exc}"
    if "exists" in expect:
        return None
    if "equals" in expect and value != expect["equals"]:
        return f"path {path}: {value!r} != {expect['equals']!r}"
    if "approx" in expect:
        want = expect["approx"]
        tol = expect.get("abs", abs(want) * expect.get("rel", 1e-6))
        if value is None or abs(value - want) > tol:
            return f"path {path}: {value!r} is not within {tol:g} of {want!r}"
    if "less" in expect and not (value is not None and value < expect["less"]):
        return f"path {path}: {value!r} is not < {expect['less']!r}"
    if "greater" in expect and not (value is not None and value > expect["greater"]):
        return f"path {path}: {value!r} is not > {expect['greater']!r}"
    if "contains" in expect and expect["contains"] not in (value if isinstance(value, str) else json.dumps(value)):
        return f"path {path}: {str(value)[:200]!r} does not contain {expect['contains']!r}"
    if "excludes" in expect and json.dumps(expect["excludes"]) in json.dumps(value):
        return f"path {path}: {str(value)[:200]!r} contains {expect['excludes']!r}"
    if "length" in expect and len(value) != expect["length"]:
        return f"path {path}: length {len(value)} != {expect['length']}"
    return None


CallTool = Callable[[str, dict], Awaitable[Any]]


async def replay(call_tool: CallTool, transcript: Transcript,
                 on_step: Callable[[StepOutcome], None] | None = None) -> list[StepOutcome]:
    """Run every step with `call_tool(name, arguments) -> CallToolResult`; returns each outcome with its
    failed checks (an empty `failures` list means the step behaved as scripted)."""
    import base64

    saved: dict[str, Any] = {}
    outcomes = []
    for index, step in enumerate(transcript.steps):
        arguments = _substitute(step.get("arguments", {}), saved)
        result = await call_tool(step["tool"], arguments)
        texts = [c.text for c in result.content if getattr(c, "type", "") == "text"]
        images = [base64.b64decode(c.data) for c in result.content if getattr(c, "type", "") == "image"]
        outcome = StepOutcome(index, step["tool"], step.get("note", ""), bool(result.is_error),
                              "\n".join(texts), result.structured_content, images, [])
        expects = step.get("expect", [])
        if not any("error" in e for e in expects) and outcome.is_error:
            outcome.failures.append(f"unexpected error: {outcome.text.splitlines()[0] if outcome.text else ''}")
        for expect in _substitute(expects, saved):
            failure = _check(expect, outcome)
            if failure:
                outcome.failures.append(failure)
        for name, path in step.get("save", {}).items():
            try:
                saved[name] = _get(outcome.structured, path)
            except (KeyError, IndexError, ValueError) as exc:
                outcome.failures.append(f"save {name}: {exc}")
        outcomes.append(outcome)
        if on_step is not None:
            on_step(outcome)
    return outcomes
