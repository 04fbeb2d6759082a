"""Load a saved model (the JSON model spec) as a `Diagram`.

```python
import jaxonomy as jx

diagram = jx.load_model("pendulum.json")   # a path, a JSON string or a dict
diagram = jx.load_model_from_dir("models/pendulum")
```
The file format is the model spec of `jaxonomy.models.spec` (what the MCP
server's `export_model` writes and `jaxonomy simulate` reads).
"""

from __future__ import annotations

import json
import pathlib

import pydantic

from ..framework.diagram import Diagram
from .build import ModelSpecError, build_diagram
from .spec import ModelSpec

__all__ = ["load_model", "load_model_from_dir", "load_spec"]


def load_spec(source: str | pathlib.Path | dict | ModelSpec) -> ModelSpec:
    """The `ModelSpec` in `source`: a `.json` path, a JSON string, a dict or a spec.

    Raises `ModelSpecError` naming the file (or "the JSON text") and the first
    schema problem.
    """
    if isinstance(source, ModelSpec):
        return source
    where = "the model dict"
    try:
        if isinstance(source, dict):
            return ModelSpec.model_validate(source)
        text = str(source)
        if isinstance(source, pathlib.Path) or not text.lstrip().startswith("{"):
            path = pathlib.Path(source)
            where = f"'{path}'"
            if not path.is_file():
                raise ModelSpecError(f"load_model: {where} is not a file; pass a path to a model .json file, "
                                     "a JSON string or a dict")
            text = path.read_text()
        else:
            where = "the JSON text"
        return ModelSpec.model_validate_json(text)
    except pydantic.ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first.get("loc", ())) or "the model"
        raise ModelSpecError(f"load_model: {where} is not a valid model: {loc}: {first['msg']} "
                             f"({exc.error_count()} problem(s) in all)") from None
    except (json.JSONDecodeError, ValueError) as exc:
        raise ModelSpecError(f"load_model: {where} is not valid JSON: {exc}") from None


def load_model(source: str | pathlib.Path | dict | ModelSpec, *, validate: bool = True) -> Diagram:
    """The `Diagram` described by a saved model (see `load_spec` for `source`).

    With `validate` (the default) the spec is checked first and every problem
    that would stop it from simulating is reported in one `ModelSpecError`,
    each with its fix.
    """
    spec = load_spec(source)
    if validate:
        from .validate import validate_spec

        problems = validate_spec(spec)
        if problems:
            detail = "; ".join(f"{p.message} (fix: {p.fix})" for p in problems[:5])
            more = f"; and {len(problems) - 5} more" if len(problems) > 5 else ""
            raise ModelSpecError(f"load_model: model '{spec.name}' will not simulate: {detail}{more}")
    return build_diagram(spec)


def load_model_from_dir(directory: str | pathlib.Path, filename: str | None = None, *,
                        validate: bool = True) -> Diagram:
    """`load_model` of the model file in `directory`.

    The file is `filename` if given, else `model.json`, else the only `.json`
    file there. Raises `ModelSpecError` when there is none or several to choose from.
    """
    folder = pathlib.Path(directory)
    if not folder.is_dir():
        raise ModelSpecError(f"load_model_from_dir: '{folder}' is not a directory")
    if filename is not None:
        return load_model(folder / filename, validate=validate)
    if (folder / "model.json").is_file():
        return load_model(folder / "model.json", validate=validate)
    found = sorted(p.name for p in folder.glob("*.json"))
    if len(found) != 1:
        what = "no .json file" if not found else f"several .json files ({', '.join(found)})"
        raise ModelSpecError(f"load_model_from_dir: '{folder}' has {what} and no model.json; "
                             "pass filename=... to choose one")
    return load_model(folder / found[0], validate=validate)
