"""Spec -> a runnable Python script that rebuilds the same model with `DiagramBuilder`.

```python
source = spec_to_python(spec)
namespace = runpy.run_path("model.py")      # after writing `source` there
diagram = namespace["build"]()
```
Running the script simulates the model to its stop time and prints the final
value of each block output. Model-level parameters become Python variables.
"""

from __future__ import annotations

import keyword
import re
from typing import Any

import numpy as np

from .build import _convert, block_type, normalize_spec
from .spec import ModelSpec, SubsystemSpec, split_port_ref

__all__ = ["spec_to_python"]


def _identifier(name: str, taken: set[str]) -> str:
    # ASCII only: Python folds identifiers to NFKC, so a full-width 'ｘ' would collide with 'x'.
    base = re.sub(r"[^0-9A-Za-z_]", "_", name)
    if not base or base[0].isdigit() or keyword.iskeyword(base) or base in taken:
        base = f"b_{base}"
    candidate, k = base, 1
    while candidate in taken:
        k += 1
        candidate = f"{base}_{k}"
    taken.add(candidate)
    return candidate


def _docstring_text(text: str) -> str:
    """`text` escaped for the inside of a \"\"\"docstring\"\"\": the string it compiles to is `text`, whatever
    it holds (backslashes, quotes, NUL and other control characters, lone surrogates)."""
    out = []
    for char in text:
        code = ord(char)
        if char == "\\" or char == '"':
            out.append("\\" + char)
        elif char in "\n\t":
            out.append(char)
        elif code < 32 or code == 127:
            out.append(f"\\x{code:02x}")
        elif 0xD800 <= code <= 0xDFFF or not char.isprintable():
            out.append(f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}")
        else:
            out.append(char)
    return "".join(out)


def _literal(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"np.array({_literal(value.tolist())})"
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        inner = ", ".join(_literal(v) for v in value)
        return f"[{inner}]" if isinstance(value, list) else f"({inner}{',' if len(value) == 1 else ''})"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_literal(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _argument(value: Any, p, params: dict, variables: dict) -> str:
    """Source for one argument: a model-parameter variable, or a literal converted like `build_diagram` does."""
    if isinstance(value, str) and value in params and (p is None or not _is_text(p)):
        return variables[value]
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_argument(v, None, params, variables)}" for k, v in value.items()) + "}"
    return _literal(_convert(value, p, params, "export"))


def _is_text(p) -> bool:
    from .build import is_string_parameter

    return is_string_parameter(p)


def _scope_function(scope: SubsystemSpec, fname: str, params: dict, variables: dict, out: list[str],
                    taken: set[str]) -> None:
    sub_functions = {}
    for sub in scope.subsystems:
        sub_fname = _identifier(f"build_{sub.name}", taken)
        _scope_function(sub, sub_fname, params, variables, out, taken)
        sub_functions[sub.name] = sub_fname
    local: set[str] = {"builder"}
    names: dict[str, str] = {}
    lines = [f"def {fname}():", f'    """Build the (sub)system {scope.name!r}."""', "    builder = jx.DiagramBuilder()"]
    for block in scope.blocks:
        info = block_type(block.type)
        known = {p.name: p for p in info.parameters}
        args = [f"{k}={_argument(v, known.get(k), params, variables)}" for k, v in block.parameters.items()]
        args.append(f"name={block.name!r}")
        var = _identifier(block.name, local | set(variables.values()))
        local.add(var)  # 'a-b' and 'a_b' must not share a variable
        names[block.name] = var
        lines.append(f"    {var} = builder.add({info.name}({', '.join(args)}))")
    for sub in scope.subsystems:
        var = _identifier(sub.name, local | set(variables.values()))
        local.add(var)
        names[sub.name] = var
        lines.append(f"    {var} = builder.add({sub_functions[sub.name]}())")

    def port(ref: str, direction: str) -> str:
        block, name = split_port_ref(ref)
        kind = "input" if direction == "in" else "output"
        return f'{names[block]}.get_{kind}_port({name!r})' + ("[0]" if direction == "in" else "")

    for c in scope.connections:
        lines.append(f"    builder.connect({port(c.source, 'out')}, {port(c.target, 'in')})")
    groups: dict[str, list[str]] = {}
    for e in scope.inputs:
        groups.setdefault(e.name, []).append(port(e.port, "in"))
    for name, targets in groups.items():
        target = targets[0] if len(targets) == 1 else "[" + ", ".join(targets) + "]"
        lines.append(f"    builder.export_input({target}, name={name!r})")
    for e in scope.outputs:
        lines.append(f"    builder.export_output({port(e.port, 'out')}, name={e.name!r})")
    lines.append(f"    return builder.build(name={scope.name!r})")
    out.extend(lines + ["", ""])


def _block_types(scope: SubsystemSpec) -> set[str]:
    found = {block_type(b.type).name for b in scope.blocks}
    for sub in scope.subsystems:
        found |= _block_types(sub)
    return found


def spec_to_python(spec: ModelSpec) -> str:
    """Python source that rebuilds `spec` (function `build()`) and simulates it when run."""
    spec = normalize_spec(spec)
    taken: set[str] = {"np", "jx", "build", "main", "STOP_TIME", "OPTIONS"} | _block_types(spec)
    variables = {name: _identifier(name, taken) for name in spec.parameters}
    body: list[str] = []
    _scope_function(spec, "build", dict(spec.parameters), variables, body, taken)
    imports = ", ".join(sorted(_block_types(spec)))
    title = spec.description or f"The model {spec.name!r}"
    solver = spec.solver
    options = [f"ode_solver_method={solver.method!r}", f"rtol={solver.rtol!r}", f"atol={solver.atol!r}"]
    if solver.max_step is not None:
        options.append(f"max_minor_step_size={solver.max_step!r}")
    head = [
        f'"""{_docstring_text(title)}',
        "",
        "Exported from a Jaxonomy model spec. `build()` returns the diagram; running this file",
        'simulates it and prints the final value of every block output."""',
        "",
        "import numpy as np",
        "",
        "import jaxonomy as jx",
    ]
    if imports:
        head.append(f"from jaxonomy.library import {imports}")
    head += ["", f"STOP_TIME = {spec.stop_time!r}", f"OPTIONS = jx.SimulatorOptions({', '.join(options)})"]
    if variables:
        head.append("")
        head += [f"{var} = {_literal(_convert(spec.parameters[name], None, {}, 'export'))}"
                 for name, var in variables.items()]
    head += ["", ""]
    tail = [
        "def main():",
        "    diagram = build()",
        "    signals = {f\"{path}.{port.name}\": port for path, leaf in diagram.leaf_paths().items()",
        "               for port in leaf.output_ports}",
        "    results = jx.simulate(diagram, diagram.create_context(), (0.0, STOP_TIME), OPTIONS,",
        "                          recorded_signals=signals)",
        "    for name, values in results.outputs.items():",
        "        print(name, np.round(np.asarray(values[-1]), 6).tolist())",
        "",
        "",
        'if __name__ == "__main__":',
        "    main()",
        "",
    ]
    return "\n".join(head + body + tail)
