"""`AcausalDiagram`: components and the connections between their physical ports."""

from __future__ import annotations

from typing import Iterable

from .core import Component
from .errors import AcausalModelError

__all__ = ["AcausalDiagram"]


class AcausalDiagram:
    """A set of components and connections: `ad.connect(cmp_a, "p", cmp_b, "n")`.

    Every port of every component must be connected. Connected ports share their
    potential (voltage, angle, position, temperature, pressure) and their flows
    (current, torque, force, heat flow, mass flow, positive into the component) sum
    to zero."""

    def __init__(self, name: str | None = None, comp_list: Iterable[Component] | None = None,
                 cnctn_list: Iterable[tuple] | None = None) -> None:
        self.name = name or "acausal_diagram"
        self.comps: list[Component] = []
        self.connections: list[tuple[Component, str, Component, str]] = []
        for comp in comp_list or ():
            self.add_component(comp)
        for cn in cnctn_list or ():
            self.connect(*cn)

    def add_component(self, comp: Component) -> None:
        if not isinstance(comp, Component):
            raise AcausalModelError(f"AcausalDiagram '{self.name}': {comp!r} is not an acausal component")
        if any(c is comp for c in self.comps):
            return
        if any(c.name == comp.name for c in self.comps):
            raise AcausalModelError(
                f"AcausalDiagram '{self.name}': two components are named '{comp.name}'; give each a unique name"
            )
        self.comps.append(comp)

    def connect(self, cmp_a: Component, port_a: str, cmp_b: Component, port_b: str) -> None:
        for comp, port in ((cmp_a, port_a), (cmp_b, port_b)):
            if not isinstance(comp, Component):
                raise AcausalModelError(f"AcausalDiagram '{self.name}': {comp!r} is not an acausal component")
            if port not in comp.ports:
                raise AcausalModelError(
                    f"{type(comp).__name__} '{comp.name}' has no port '{port}'; its ports are {sorted(comp.ports)}"
                )
        da, db = cmp_a.ports[port_a].domain, cmp_b.ports[port_b].domain
        if da != db:
            raise AcausalModelError(
                f"cannot connect {type(cmp_a).__name__} '{cmp_a.name}' port '{port_a}' ({da}) to "
                f"{type(cmp_b).__name__} '{cmp_b.name}' port '{port_b}' ({db}): the domains differ"
            )
        self.add_component(cmp_a)
        self.add_component(cmp_b)
        self.connections.append((cmp_a, port_a, cmp_b, port_b))
