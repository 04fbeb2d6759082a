"""Acausal models from JSON: the `AcausalModel` block of the library catalog.

A model spec (and so an MCP agent) writes an acausal network as one block:

```json
{"type": "AcausalModel", "name": "plant", "parameters": {
   "components": [{"type": "electrical.VoltageSource", "name": "vs", "parameters": {"v": 1.0}},
                  {"type": "electrical.Resistor", "name": "r1", "parameters": {"R": 1.0}},
                  {"type": "electrical.Capacitor", "name": "c1", "parameters": {"C": 1.0}},
                  {"type": "electrical.Ground", "name": "g"},
                  {"type": "electrical.VoltageSensor", "name": "vm"}],
   "connections": [["vs.p", "r1.p"], ["r1.n", "c1.p"], ["c1.n", "vs.n"], ["vs.n", "g.p"],
                   ["vm.p", "c1.p"], ["vm.n", "g.p"]]}}
```

The block compiles the network when it is built; its ports are the sensors' outputs and
the enabled causal inputs, its parameters `f"{component}_{symbol}"` as for any
`AcausalSystem`. `component_types()` and `describe_component(type)` list what exists.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from typing import Any

from ..framework.metadata import ParamDoc, PortDoc, block_info
from .errors import AcausalModelError
from .system import AcausalSystem

__all__ = ["AcausalModel", "component_types", "describe_component"]

_DOMAINS = ("electrical", "rotational", "translational", "thermal", "fluid", "hydraulic", "battery")


def component_types() -> dict[str, type]:
    """`{"domain.Class": class}` for every acausal component."""
    from .core import Component

    out = {}
    for domain in _DOMAINS:
        mod = importlib.import_module(f"jaxonomy.acausal.{domain}")
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if isinstance(obj, type) and issubclass(obj, Component) and name not in ("ElecTwoPin", "FluidComponent"):
                out[f"{domain}.{name}"] = obj
    return out


def _component_class(type_name: Any, where: str) -> type:
    types = component_types()
    if not isinstance(type_name, str) or type_name not in types:
        close = difflib.get_close_matches(str(type_name), list(types), n=3, cutoff=0.5)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise AcausalModelError(f"{where}: unknown component type {type_name!r}{hint}. describe_component lists "
                                "the parameters of each of: " + ", ".join(sorted(types)))
    return types[type_name]


def describe_component(type_name: str) -> dict:
    """Parameters (with defaults), ports (with domains), inputs and outputs of one component type,
    read from an instance built with its defaults."""
    from .core import EqnEnv

    cls = _component_class(type_name, "describe_component")
    sig = inspect.signature(cls.__init__)
    params = {k: (None if p.default is inspect.Parameter.empty else p.default)
              for k, p in sig.parameters.items()
              if k not in ("self", "ev", "name") and p.kind == p.POSITIONAL_OR_KEYWORD}
    comp = cls(EqnEnv(), name="x")
    return {
        "type": type_name,
        "summary": (inspect.getdoc(cls) or "").split("\n\n")[0],
        "parameters": params,
        "ports": {n: p.domain for n, p in comp.ports.items()},
        "outputs": [o.port_name[2:] for o in comp.outputs],
        "inputs": [u.port_name[2:] for u in comp.inputs],
    }


def _split(ref: Any, where: str) -> tuple[str, str]:
    if not isinstance(ref, str) or ref.count(".") != 1:
        raise AcausalModelError(f"{where}: {ref!r} is not 'component.port'")
    comp, port = ref.split(".")
    return comp, port


def build_network(components: list, connections: list):
    """`(EqnEnv, AcausalDiagram)` from the JSON lists."""
    from .core import EqnEnv
    from .diagram import AcausalDiagram

    ev = EqnEnv()
    ad = AcausalDiagram()
    comps: dict[str, Any] = {}
    if not isinstance(components, (list, tuple)) or not components:
        raise AcausalModelError("AcausalModel: components must be a non-empty list of "
                                "{'type': 'domain.Class', 'name': ..., 'parameters': {...}}")
    for k, item in enumerate(components):
        where = f"AcausalModel component {k}"
        if not isinstance(item, dict) or "type" not in item or "name" not in item:
            raise AcausalModelError(f"{where}: write it as {{'type': 'domain.Class', 'name': ..., 'parameters': {{}}}}")
        extra = set(item) - {"type", "name", "parameters"}
        if extra:
            raise AcausalModelError(f"{where} ('{item['name']}'): unknown keys {sorted(extra)}")
        cls = _component_class(item["type"], f"{where} ('{item['name']}')")
        kwargs = dict(item.get("parameters") or {})
        known = [k2 for k2 in inspect.signature(cls.__init__).parameters if k2 not in ("self", "ev", "name")]
        for key in kwargs:
            if key not in known:
                raise AcausalModelError(f"{item['type']} '{item['name']}' has no parameter '{key}'; its parameters "
                                        f"are {known}")
        if item["name"] in comps:
            raise AcausalModelError(f"AcausalModel: two components are named '{item['name']}'")
        kwargs = {key: (list(v) if hasattr(v, "tolist") else v) for key, v in kwargs.items()}
        comp = cls(ev, name=item["name"], **kwargs)
        comps[item["name"]] = comp
        ad.add_component(comp)
    for k, pair in enumerate(connections or []):
        where = f"AcausalModel connection {k}"
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise AcausalModelError(f"{where}: write it as ['component.port', 'component.port'], got {pair!r}")
        (ca, pa), (cb, pb) = _split(pair[0], where), _split(pair[1], where)
        for cname in (ca, cb):
            if cname not in comps:
                raise AcausalModelError(f"{where}: no component named '{cname}'; the components are {sorted(comps)}")
        ad.connect(comps[ca], pa, comps[cb], pb)
    return ev, ad


_EXAMPLE = {
    "components": [
        {"type": "electrical.VoltageSource", "name": "vs", "parameters": {"v": 1.0}},
        {"type": "electrical.Resistor", "name": "r1", "parameters": {"R": 1.0}},
        {"type": "electrical.Capacitor", "name": "c1", "parameters": {"C": 1.0}},
        {"type": "electrical.Ground", "name": "g"},
        {"type": "electrical.VoltageSensor", "name": "vm"},
    ],
    "connections": [["vs.p", "r1.p"], ["r1.n", "c1.p"], ["c1.n", "vs.n"], ["vs.n", "g.p"], ["vm.p", "c1.p"],
                    ["vm.n", "g.p"]],
}


@block_info(
    category="acausal",
    summary="An acausal (equation-based) physical network compiled into one block.",
    description="Components (electrical, rotational, translational, thermal, fluid, hydraulic, battery) joined at "
                "physical ports; the acausal compiler derives and index-reduces the equations. Output ports: "
                "the sensors' outputs, named '<component>_<quantity>' (e.g. 'vm_v'); input ports: the enabled "
                "causal inputs, '<component>_<symbol>' (e.g. 'vs_v' with enable_voltage_port). Parameters in "
                "the context: '<component>_<symbol>' (e.g. 'r1_R'). See docs/acausal.md.",
    parameters={
        "components": ParamDoc("List of {'type': 'domain.Class' (e.g. 'electrical.Resistor'), 'name': identifier, "
                               "'parameters': {...}}.", type="list"),
        "connections": ParamDoc("List of ['component.port', 'component.port'] pairs joining physical ports "
                                "(e.g. ['r1.n', 'c1.p']).", type="list"),
        "scale": ParamDoc("Integrate each state divided by a nominal magnitude and equilibrate the algebraic "
                          "equations (AcausalCompiler(scale=True)), for networks whose states differ by orders "
                          "of magnitude (volts and micro-amps); outputs stay physical, the state is scaled.",
                          type="bool"),
    },
    inputs=[PortDoc("{name}", "A causal input of a component ('<component>_<symbol>').", "()")],
    outputs=[PortDoc("{name}", "A sensor output ('<component>_<quantity>'), or 'x', the state, with no sensor.")],
    example_args=_EXAMPLE,
    example=f"AcausalModel(components={_EXAMPLE['components']!r}, connections={_EXAMPLE['connections']!r})",
)
class AcausalModel(AcausalSystem):
    """An `AcausalSystem` built from JSON-style component and connection lists; `scale=True` compiles
    it with `AcausalCompiler(scale=True)` (see docs/acausal.md, Scaling)."""

    def __init__(self, components: list, connections: list, name: str | None = None, scale: bool = False,
                 **kwargs: Any) -> None:
        from .compiler import AcausalCompiler

        ev, ad = build_network(components, connections)
        model, z0 = AcausalCompiler(ev, ad, scale=bool(scale)).generate_model()
        super().__init__(model, z0, name=name, **kwargs)
