"""Diagrams: blocks wired together, nested to any depth."""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any, Iterator

from .context import DiagramContext
from .errors import (  # AlgebraicLoopError: importable from here, as in Jaxonomy 3.1
    AlgebraicLoopError,
    BuilderError,
    DisconnectedInputError,
    EmptyDiagramError,
    ParameterError,
    StaticParameterError,
    SystemNameNotUniqueError,
)
from .leaf_system import LeafSystem
from .ports import InputPort, OutputPort
from .system_base import SystemBase

__all__ = ["Diagram", "DiagramBuilder", "AlgebraicLoopError"]


class Diagram(SystemBase):
    """A built diagram. Children are reached by name: `diagram["plant"]`."""

    def __init__(self, nodes, connection_map, exported_inputs, exported_outputs, name="root", ui_id=None):
        super().__init__(name=name, ui_id=ui_id)
        self.nodes: list[SystemBase] = list(nodes)
        # {(dest_system, dest_index): (src_system, src_index)}
        self.connection_map: dict = dict(connection_map)
        self.exported_inputs: list[tuple[str, list[InputPort]]] = exported_inputs
        self.exported_outputs: list[tuple[str, OutputPort]] = exported_outputs
        self._parameter_overrides: dict[str, Any] = {}
        # Diagram-level parameters, `{name: Parameter}` (`DiagramBuilder.build(parameters=...)`; see
        # framework/diagram_parameters.py): a context changes them by name, and so every block
        # parameter built from them.
        self.parameters: dict[str, Any] = {}
        for node in self.nodes:
            node.parent = self
        for index, (port_name, _) in enumerate(exported_inputs):
            self.input_ports.append(InputPort(self, index, port_name))
        for index, (port_name, inner) in enumerate(exported_outputs):
            port = OutputPort(self, index, port_name, units=inner.units)
            port.inner = inner
            self.output_ports.append(port)

    # -- structure --------------------------------------------------------------
    def __getitem__(self, name: str) -> SystemBase:
        for node in self.nodes:
            if node.name == name:
                return node
        raise KeyError(
            f"diagram '{self.name}' has no child named '{name}'; its children are {[n.name for n in self.nodes]}"
        )

    def __iter__(self) -> Iterator[SystemBase]:
        return iter(self.nodes)

    def __len__(self) -> int:
        return len(self.nodes)

    def find_system_with_path(self, path: str) -> SystemBase:
        system: SystemBase = self
        for part in path.split("."):
            if not isinstance(system, Diagram):
                raise KeyError(f"'{system.name}' is a leaf block; it has no child '{part}' (path '{path}')")
            system = system[part]
        return system

    def leaves(self) -> list[LeafSystem]:
        out: list[LeafSystem] = []
        for node in self.nodes:
            out.extend(node.leaves())
        return out

    def leaf_paths(self, prefix: str = "") -> dict[str, LeafSystem]:
        out: dict[str, LeafSystem] = {}
        for node in self.nodes:
            path = f"{prefix}{node.name}"
            if isinstance(node, Diagram):
                out.update(node.leaf_paths(prefix=path + "."))
            else:
                out[path] = node
        return out

    def resolve_parameter_path(self, path: str) -> tuple[LeafSystem, str]:
        """`"sub.block.param"` -> (block, "param"), with an error naming what exists."""
        block_path, _, name = path.rpartition(".")
        if not block_path:
            raise ParameterError(f"parameter path '{path}' must look like 'block.param'")
        try:
            block = self.find_system_with_path(block_path)
        except KeyError as exc:
            raise ParameterError(f"parameter path '{path}': {exc.args[0]}") from None
        if not isinstance(block, LeafSystem):
            raise ParameterError(f"parameter path '{path}': '{block_path}' is a diagram, not a block")
        if name in block._static_parameters:
            raise StaticParameterError(
                f"parameter '{path}' is static (it shapes the model); build a new block to change it"
            )
        if name not in block._dynamic_parameters:
            block._raise_unknown_parameter(name)
        return block, name

    # -- parameters -------------------------------------------------------------
    def list_parameters(self) -> dict[str, Any]:
        out = {}
        for path, leaf in self.leaf_paths().items():
            defaults = dict(leaf.parameters)
            for name in leaf._dynamic_parameters:
                defaults[name] = self._parameter_overrides.get(f"{path}.{name}", defaults[name])
            out.update({f"{path}.{k}": v for k, v in defaults.items()})
        return out

    def get_parameter(self, path: str) -> Any:
        params = self.list_parameters()
        if path not in params:
            self.resolve_parameter_path(path)  # raises a helpful error
        return params[path]

    def with_parameters(self, values: dict[str, Any]) -> "Diagram":
        """A view of this diagram with other parameter defaults.

        It shares blocks (and compiled programs) with this diagram: no copy is made,
        so ports of the original blocks stay valid.
        """
        values = self.expand_diagram_parameters(values)
        for path in values:
            self.resolve_parameter_path(path)
        other = copy.copy(self)
        other._parameter_overrides = {**self._parameter_overrides, **values}
        return other

    def expand_diagram_parameters(self, values: dict[str, Any]) -> dict[str, Any]:
        """`values` with each diagram-level parameter ("k", "sub.k") replaced by the block
        parameters built from it, `{"block.param": new value}` (block paths pass through)."""
        from .diagram_parameters import find_diagram_parameter, leaf_updates

        levels = {p: v for p, v in values.items() if find_diagram_parameter(self, p) is not None}
        if not levels:
            return values
        out = {p: v for p, v in values.items() if p not in levels}
        paths = {id(leaf): path for path, leaf in self.leaf_paths().items()}
        for leaf, name, value in leaf_updates(self, levels):
            out.setdefault(f"{paths[id(leaf)]}.{name}", value)  # an explicit block path wins
        return out

    def with_parameter(self, path: str, value: Any) -> "Diagram":
        return self.with_parameters({path: value})

    # -- contexts ---------------------------------------------------------------
    def create_context(self, time: float = 0.0, check_types: bool = True) -> DiagramContext:
        """The default context at `time`: every leaf's default state and parameters.

        Raises `AlgebraicLoopError` for a loop without delay and, with `check_types`
        (the default), `ShapeError` (a `StaticError`) when a block's callbacks clash on
        the shapes they are given (traced once per diagram structure)."""
        from .context import LeafContext, time_array
        from .plan import get_plan, resolve_deferred_defaults

        for leaf in self.leaves():  # Jaxonomy 3.1-style blocks that configure themselves in initialize
            if type(leaf).initialize is not LeafSystem.initialize:
                leaf._run_initialize_hook()
        get_plan(self)  # builds the plan: checks wiring and algebraic loops
        t = time_array(time)
        subs = {}
        for leaf in self.leaves():
            # Deferred defaults need the leaf's inputs: resolved below for the whole diagram.
            subs[leaf.system_id] = LeafContext(leaf, t, leaf.default_state(), leaf.default_parameters())
        ctx = DiagramContext(self, t, subs)
        if self._parameter_overrides:
            ctx = ctx.with_parameters(self._parameter_overrides)
        ctx = resolve_deferred_defaults(self, ctx)
        if check_types:  # a shape clash is a StaticError here, not an error inside the first run
            from .validate import check_shapes_once

            check_shapes_once(get_plan(self), ctx)
        return ctx

    def check_no_algebraic_loops(self) -> None:
        from .plan import get_plan

        get_plan(self)

    def pprint(self, output: Any = print, fancy: bool = True) -> str:
        """The tree of systems, one per line, passed to `output` (a print-like
        callable such as `logger.debug`; None: not printed) and returned.
        `fancy` draws the tree with box characters, otherwise with indentation."""
        lines = []

        def walk(system: SystemBase, prefix: str, last: bool, depth: int) -> None:
            label = f"{system.name} ({type(system).__name__})"
            if not fancy:
                lines.append("  " * depth + label)
            else:
                lines.append(prefix + ("" if depth == 0 else ("└── " if last else "├── ")) + label)
            if isinstance(system, Diagram):
                inner = prefix + ("" if depth == 0 else ("    " if last else "│   "))
                for k, child in enumerate(system.nodes):
                    walk(child, inner, k == len(system.nodes) - 1, depth + 1)

        walk(self, "", True, 0)
        text = "\n".join(lines)
        if output is not None:
            output(text)
        return text

    # -- Jaxonomy 3.1 members ---------------------------------------------------
    @property
    def num_systems(self) -> int:
        """How many systems this diagram holds directly (children, not grandchildren)."""
        return len(self.nodes)

    @property
    def has_mass_matrix(self) -> bool:
        """Whether any leaf declares a mass matrix other than the identity."""
        return any(leaf.has_mass_matrix for leaf in self.leaves())

    @property
    def zero_crossing_events(self) -> "ZeroCrossingEvents":
        """The zero-crossing events a run of this diagram locates, in leaf order (`.events`, `len`);
        index k is the k-th guard of the diagram's plan."""
        from .plan import get_plan

        return ZeroCrossingEvents([entry.event for entry in get_plan(self).zero_crossings])

    def check_types(self, context: DiagramContext) -> None:
        """Static checks of a context for this diagram: every block's outputs and
        derivatives evaluate with consistent shapes (`validate_diagram`, raising
        the first error found)."""
        from .validate import validate_diagram

        validate_diagram(self, context, raise_on_error=True)

    def eval_subsystem_output_port(self, context: DiagramContext, locator: tuple) -> Any:
        """Value of output `locator = (system, port_index)` of any block inside, at the root `context`."""
        system, index = locator
        return system.output_ports[index].eval(context)

    def eval_subsystem_input_port(self, context: DiagramContext, locator: tuple) -> Any:
        """Value input `locator = (system, port_index)` of any block inside sees, at the root `context`."""
        system, index = locator
        return system.input_ports[index].eval(context)

    def eval_time_derivatives(self, context: DiagramContext) -> list:
        """One time derivative per leaf with continuous state, in leaf order, at `context`."""
        from .plan import context_arrays, get_plan

        plan = get_plan(self)
        t, states, params = context_arrays(plan, context)
        derivs = plan.derivatives(t, states, params, plan.fixed_external_inputs())
        return [derivs[i] for i in range(len(plan.leaves)) if plan.has_continuous[i]]


class ZeroCrossingEvents:
    """A diagram's zero-crossing events: `events` (a list) and `len()`."""

    def __init__(self, events: list):
        self.events = list(events)

    def __len__(self) -> int:
        return len(self.events)

    def __iter__(self):
        return iter(self.events)

    def __repr__(self) -> str:
        return f"ZeroCrossingEvents({len(self.events)} events)"


_CHECK_MODES = (None, False, True, "warn", "error")


def _check_builder_options(validate_rates_at_connect, unit_conversion, auto_insert_rate_transitions) -> None:
    if validate_rates_at_connect not in _CHECK_MODES:
        raise BuilderError(
            f"DiagramBuilder(validate_rates_at_connect={validate_rates_at_connect!r}) must be None, True, 'warn' or "
            "'error'")
    if unit_conversion == "auto":
        raise BuilderError(
            "DiagramBuilder(unit_conversion='auto') is not supported: units are not converted automatically; "
            "pass unit_conversion='warn' or 'error' to check that connected ports declare the same units, and "
            "scale signals with a Gain block")
    if unit_conversion not in (None, False, "none", "warn", "error"):
        raise BuilderError(
            f"DiagramBuilder(unit_conversion={unit_conversion!r}) must be None, 'warn' or 'error'")
    if auto_insert_rate_transitions not in (None, False):
        raise BuilderError(
            f"DiagramBuilder(auto_insert_rate_transitions={auto_insert_rate_transitions!r}) is not supported: "
            "blocks of different rates may be connected directly (a sample-and-hold output holds its value "
            "between ticks); drop the argument, or add a ZeroOrderHold where a signal must be resampled")


def _report(mode, message: str) -> None:
    """'warn' warns; True and 'error' raise `BuilderError`; None/False do nothing."""
    if mode in (None, False, "none"):
        return
    if mode == "warn":
        warnings.warn(message, UserWarning, stacklevel=3)
        return
    raise BuilderError(message)


def _rates(system: SystemBase) -> set[float]:
    """The finite periods of a leaf's periodic updates and sampled outputs (empty: not discrete)."""
    return {p.period for p in getattr(system, "_periodic", ()) if math.isfinite(p.period)}


class DiagramBuilder:
    """Collects systems and connections, then `build()`s a `Diagram`."""

    def __init__(self, *, validate_rates_at_connect=None, unit_conversion=None, auto_insert_rate_transitions=False):
        """`validate_rates_at_connect`: None (default, no check), 'warn', or True/'error'
        (raise `BuilderError`) when `connect` joins two discrete blocks that share no
        period. `unit_conversion`: None (default, no check), 'warn' or 'error' when the
        two ports declare different units; 'auto' (automatic conversion) is not
        available and raises. `auto_insert_rate_transitions` must stay False."""
        _check_builder_options(validate_rates_at_connect, unit_conversion, auto_insert_rate_transitions)
        self._validate_rates = validate_rates_at_connect
        self._unit_check = unit_conversion
        self._nodes: list[SystemBase] = []
        self._connections: dict = {}
        self._exported_inputs: list[tuple[str, list[InputPort]]] = []
        self._exported_outputs: list[tuple[str, OutputPort]] = []
        self._built = False
        self._unnamed_counts: dict[str, int] = {}

    def _check_not_built(self) -> None:
        if self._built:
            raise BuilderError("DiagramBuilder: build has already been called; create a new DiagramBuilder")

    def add(self, *systems: SystemBase):
        self._check_not_built()
        for system in systems:
            if not isinstance(system, SystemBase):
                raise BuilderError(f"DiagramBuilder.add: expected a LeafSystem or Diagram, got {type(system).__name__}")
            if any(system is node for node in self._nodes):
                raise BuilderError(f"System {system.name} is already registered with this builder")
            if system.parent is not None:
                raise BuilderError(
                    f"System {system.name} already belongs to diagram '{system.parent.name}'; create a new block"
                )
            if not system.name_given:
                base = system.name
                while True:
                    k = self._unnamed_counts.get(base, 0)
                    self._unnamed_counts[base] = k + 1
                    candidate = f"{base}_{k}"
                    if all(n.name != candidate for n in self._nodes):
                        break
                system.name = candidate
            elif any(n.name == system.name for n in self._nodes):
                raise SystemNameNotUniqueError(
                    f"System name {system.name} is not unique in this diagram; give each block its own name"
                )
            self._nodes.append(system)
        return systems[0] if len(systems) == 1 else list(systems)

    def _check_registered(self, system: SystemBase) -> None:
        if not any(system is node for node in self._nodes):
            raise BuilderError(f"System {system.name} is not registered; add it to the builder before connecting it")

    def connect(self, src: OutputPort, dest: InputPort) -> None:
        self._check_not_built()
        if not isinstance(src, OutputPort):
            raise BuilderError(f"connect: source {src!r} must be an output port (output_ports[i])")
        if not isinstance(dest, InputPort):
            raise BuilderError(f"connect: destination {dest!r} must be an input port (input_ports[i])")
        self._check_registered(src.system)
        self._check_registered(dest.system)
        key = (dest.system, dest.index)
        if key in self._connections or any(dest in targets for _, targets in self._exported_inputs):
            raise BuilderError(
                f"Input port {dest.index} ('{dest.name}') of {dest.system.name} is already connected; "
                "disconnect it first or use another input"
            )
        self._check_connection(src, dest)
        self._connections[key] = (src.system, src.index)

    def _check_connection(self, src: OutputPort, dest: InputPort) -> None:
        """The checks `validate_rates_at_connect` and `unit_conversion` ask for."""
        if self._unit_check not in (None, False, "none") and src.units is not None and dest.units is not None \
                and str(src.units) != str(dest.units):
            _report(self._unit_check,
                    f"connect: {src.system.name}.{src.name} is in {src.units} but {dest.system.name}.{dest.name} "
                    f"expects {dest.units}; convert the signal (a Gain block) or fix the declared units")
        if self._validate_rates not in (None, False):
            src_rates, dest_rates = _rates(src.system), _rates(dest.system)
            if src_rates and dest_rates and not src_rates & dest_rates:
                _report("error" if self._validate_rates is True else self._validate_rates,
                        f"connect: {src.system.name} runs at period(s) {sorted(src_rates)} but {dest.system.name} "
                        f"at {sorted(dest_rates)}; give them a common period or resample with a ZeroOrderHold")

    def export_input(self, port: InputPort | list[InputPort], name: str | None = None) -> int:
        self._check_not_built()
        targets = port if isinstance(port, list) else [port]
        for target in targets:
            self._check_registered(target.system)
            if (target.system, target.index) in self._connections:
                raise BuilderError(f"Input port '{target.name}' of {target.system.name} is already connected")
        name = name or f"{targets[0].system.name}_{targets[0].name}"
        if any(n == name for n, _ in self._exported_inputs):
            raise BuilderError(f"exported input name '{name}' is already used; pass another name")
        self._exported_inputs.append((name, targets))
        return len(self._exported_inputs) - 1

    def export_output(self, port: OutputPort, name: str | None = None) -> int:
        self._check_not_built()
        self._check_registered(port.system)
        name = name or f"{port.system.name}_{port.name}"
        if any(n == name for n, _ in self._exported_outputs):
            raise BuilderError(f"exported output name '{name}' is already used; pass another name")
        self._exported_outputs.append((name, port))
        return len(self._exported_outputs) - 1

    def build(self, name: str = "root", ui_id: str | None = None, parameters: dict | None = None) -> Diagram:
        self._check_not_built()
        if not self._nodes:
            raise EmptyDiagramError(f"Cannot compile an empty diagram: {name}; add systems to the DiagramBuilder "
                                    "before build()")
        for port_name, targets in self._exported_inputs:
            if not targets:
                raise DisconnectedInputError(f"exported input '{port_name}' is not connected to any block input")
        from .diagram_parameters import checked_parameters

        levels = checked_parameters(parameters, name)
        self._built = True
        diagram = Diagram(self._nodes, self._connections, self._exported_inputs, self._exported_outputs, name, ui_id)
        diagram.parameters = levels
        return diagram
