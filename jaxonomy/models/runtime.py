"""A model spec compiled once per structure, run with new values many times.

```python
model = CompiledModel(spec)                     # spec -> diagram, once
context = model.context_for(new_spec)            # new parameter values and initial states, same programs
run = model.simulate(context, 10.0, model.ports(["plant.out_0"]))
run.compiled                                     # False: the program of this structure was reused
```

The *structure key* (`structure_key(spec)`) is what compiled programs depend on: block types and names,
static parameters, connections and exports, and the shapes and dtypes of every value that enters a
program as data: each block's dynamic parameters (all of them, also those left at their defaults) and its
default state (so an `ExpressionODE` `initial_state`, a plant's `x0`, an LTI system's
`initialize_states` are values, not structure). Two specs with the same key share one `CompiledModel`;
`ModelCache` keeps them, least recently used first out.

Blocks are built one at a time and kept by their spec (`_BlockCache`), so a new value rebuilds only the
block it belongs to, never the whole diagram.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import threading
import time as _time
from typing import Any

import jax
import numpy as np

from ..framework.context import DiagramContext, LeafContext, as_parameter_value
from ..framework.diagram import Diagram
from ..framework.errors import InputNotConnectedError, ParameterError, StaticParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.ports import OutputPort
from ..optimization.fitting import signal_component, signal_values
from .build import build_diagram, find_input_port, find_output_port, find_system, make_block
from .spec import BlockSpec, ModelSpec, SubsystemSpec

__all__ = ["CompiledModel", "ModelCache", "Run", "structure_key", "STATE_PARAMETERS", "default_max_step",
           "signal_component", "signal_values"]

# Constructor arguments that only set a block's default state (checked by tests/models/test_runtime.py:
# a new value through the cached program gives the fresh build's result).
STATE_PARAMETERS = frozenset({"x0", "initial_state", "initialize_states"})


def default_max_step(stop_time: float) -> float:
    """A power of two near stop_time / 400: enough samples for faithful summaries and plots."""
    return 2.0 ** math.floor(math.log2(stop_time / 400.0))


def _resolve_refs(value: Any, params: dict) -> Any:
    if isinstance(value, str) and value in params:
        return params[value]
    if isinstance(value, list):
        return [_resolve_refs(v, params) for v in value]
    if isinstance(value, dict):
        return {k: _resolve_refs(v, params) for k, v in value.items()}
    return value


def _shape(value: Any) -> list:
    arr = np.asarray(value)
    return [list(arr.shape), str(arr.dtype)]


def _tree_shape(value: Any) -> Any:
    if value is None:
        return None
    if callable(value) and not hasattr(value, "shape"):
        return "deferred"  # resolved from the block's inputs when a context is made
    leaves, treedef = jax.tree_util.tree_flatten(value)
    return [str(treedef), [_shape(x) for x in leaves]]


class _BlockCache:
    """Built blocks by their spec (type, name, parameters and the model parameters), LRU."""

    def __init__(self, size: int = 1024):
        self.size = size
        self._items: collections.OrderedDict[str, LeafSystem] = collections.OrderedDict()
        self._lock = threading.Lock()

    def get(self, block: BlockSpec, params: dict) -> LeafSystem:
        key = json.dumps([block.type, block.name, block.parameters, params], sort_keys=True, default=str)
        with self._lock:
            leaf = self._items.get(key)
            if leaf is not None:
                self._items.move_to_end(key)
                return leaf
        leaf = make_block(block, params)
        with self._lock:
            self._items[key] = leaf
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return leaf


_BLOCKS = _BlockCache()


def _block_key(block: BlockSpec, params: dict, leaf: LeafSystem) -> list:
    dynamic = leaf.dynamic_parameters
    static = leaf.static_parameters
    fixed = {}
    for k, v in block.parameters.items():
        if k in dynamic:
            continue
        if isinstance(v, dict) and v and all(kk in dynamic for kk in v):
            continue  # a mapping of dynamic parameters (ExpressionODE's `parameters`)
        if k in STATE_PARAMETERS and k not in static:
            continue  # enters through the default state below
        fixed[k] = _resolve_refs(v, params)
    state = leaf.default_state()
    return [block.type, block.name, fixed, {k: _shape(v) for k, v in sorted(dynamic.items())},
            [_tree_shape(state.continuous_state), _tree_shape(state.discrete_state), _tree_shape(state.mode)]]


def _leaves(spec: ModelSpec, blocks: _BlockCache = _BLOCKS) -> tuple[dict[str, LeafSystem], str]:
    """Every block built (from the cache where it was built before), by path, and the structure key."""
    params = dict(spec.parameters)
    leaves: dict[str, LeafSystem] = {}

    def scope(s: SubsystemSpec, prefix: str) -> dict:
        keys = []
        for b in s.blocks:
            leaf = blocks.get(b, params)
            leaves[prefix + b.name] = leaf
            keys.append(_block_key(b, params, leaf))
        return {
            "blocks": keys,
            "subsystems": [[x.name, scope(x, f"{prefix}{x.name}.")] for x in s.subsystems],
            "connections": sorted([c.source, c.target] for c in s.connections),
            "inputs": [[e.name, e.port] for e in s.inputs],
            "outputs": [[e.name, e.port] for e in s.outputs],
        }

    return leaves, json.dumps(scope(spec, ""), sort_keys=True, default=str)


def structure_key(spec: ModelSpec) -> str:
    """What compiled programs of `spec` depend on (see the module docstring)."""
    return _leaves(spec)[1]


@dataclasses.dataclass
class Run:
    time: np.ndarray
    outputs: dict[str, np.ndarray]
    stats: Any
    wall_time_s: float
    compiled: bool  # this call traced (compiled) a new program
    event_times: dict | None = None  # {zero-crossing event index: times} with record_event_times


class CompiledModel:
    """One structure: its diagram (built once), a base context, and the programs compiled for it."""

    def __init__(self, spec: ModelSpec):
        self.diagram: Diagram = build_diagram(spec)
        self.base = self.diagram.create_context()
        self.key = structure_key(spec)
        self.functions: dict = {}  # jitted helpers of this structure (fit losses), by the caller's key
        self._paths = self.diagram.leaf_paths()
        self._sample_sizes: dict[tuple, int] = {}

    # -- values -------------------------------------------------------------------
    def context_for(self, spec: ModelSpec) -> DiagramContext:
        """The base context holding `spec`'s parameter values and initial states (same structure)."""
        fresh, key = _leaves(spec)
        if key != self.key:
            raise ParameterError("the spec's structure differs from this compiled model's; build a new "
                                 "CompiledModel (or use ModelCache.get)")
        base = self.base
        subs = dict(base.subcontexts)
        for path, leaf in self._paths.items():
            new = fresh[path]
            sub = subs[leaf.system_id]
            params = {k: as_parameter_value(k, sub.parameters.get(k), v) for k, v in new.dynamic_parameters.items()}
            state = sub.state
            default = new.default_state()
            if default.continuous_state is not None:
                state = state.with_continuous_state(default.continuous_state)
            if default.discrete_state is not None and not callable(default.discrete_state):
                state = state.with_discrete_state(default.discrete_state)
            if default.mode is not None:
                state = state.with_mode(default.mode)
            subs[leaf.system_id] = LeafContext(leaf, sub.time, state, params)
        return DiagramContext(self.diagram, base.time, subs)

    # -- signals ------------------------------------------------------------------
    def signal_names(self) -> list[str]:
        """Every block output as 'block.port', in block order."""
        return [f"{p}.{port.name}" for p, leaf in self._paths.items() for port in leaf.output_ports]

    def expand(self, refs: list[str]) -> list[str]:
        """Signal references ('block.port', 'block.port[i]') under their port's name (one name per signal: a
        port given by index is named), with 'block' or 'block.*' expanded to the block's outputs; each is
        checked (an unknown block or port raises, naming the known ones)."""
        out: list[str] = []
        for ref in refs:
            ref = ref.strip()
            name = ref[:-2] if ref.endswith(".*") else ref
            if ref.endswith(".*") or "." not in ref:
                system = find_system(self.diagram, name)
                out += [f"{name}.{p.name}" for p in system.output_ports]
            else:  # by the port's name, whatever form was given ('kf.out_0' or 'kf.0' is 'kf.x_hat')
                base = signal_component(ref)[0]
                out.append(self.canonical_output(base) + ref[len(base):])
        return list(dict.fromkeys(out))

    def ports(self, refs: list[str]) -> dict[str, OutputPort]:
        """{'block.port': port} for recording (raises naming the block or port when one is unknown)."""
        return {ref: find_output_port(self.diagram, ref) for ref in refs}

    def canonical_input(self, ref: str) -> str:
        return f"{ref.rpartition('.')[0]}.{find_input_port(self.diagram, ref).name}"

    def canonical_output(self, ref: str) -> str:
        return f"{ref.rpartition('.')[0]}.{find_output_port(self.diagram, ref).name}"

    def check_inputs_connected(self) -> None:
        """Raise `InputNotConnectedError` naming the first block input nothing drives."""
        from ..framework.plan import get_plan

        plan = get_plan(self.diagram)
        fixed = plan.fixed_external_inputs()
        for i, sources in enumerate(plan.sources):
            for k, src in enumerate(sources):
                if src.kind == "unconnected" or (src.kind == "external" and fixed[src.port] is None):
                    leaf = plan.leaves[i]
                    port = f"{plan.paths[i]}.{leaf.input_ports[k].name}"
                    raise InputNotConnectedError(
                        f"input '{port}' of {type(leaf).__name__} is not connected; connect an output to it, "
                        f"e.g. connect('<block>.out_0', '{port}'), first (validate_model lists every problem)")

    def sample_elements(self, ports: dict[str, OutputPort]) -> int:
        """Values one recorded sample of `ports` holds, from their shapes (`jax.eval_shape`, nothing is
        computed); shapes are structure, so each set of ports is sized once. A port that cannot be traced
        alone counts 0 (the run itself sizes it)."""
        key = tuple(ports)
        size = self._sample_sizes.get(key)
        if size is None:
            size = 0
            for port in ports.values():
                try:
                    shape = jax.eval_shape(port.eval, self.base)
                except Exception:  # noqa: BLE001 - see the docstring
                    continue
                size += sum(int(np.prod(np.shape(leaf))) for leaf in jax.tree_util.tree_leaves(shape))
            self._sample_sizes[key] = size
        return size

    def state_elements(self, context: DiagramContext) -> int:
        """Continuous-state values of `context`, over every block."""
        total = 0
        for leaf in self._paths.values():
            x = context[leaf.system_id].continuous_state
            total += int(np.size(x)) if x is not None else 0
        return total

    # -- runs ---------------------------------------------------------------------
    def compile_count(self) -> int:
        from ..simulation.simulator import compile_count

        return compile_count(self.diagram)

    def simulate(self, context: DiagramContext, stop_time: float, ports: dict[str, OutputPort],
                 options=None) -> Run:
        """`jaxonomy.simulate` from 0 to `stop_time` recording `ports`; `Run.compiled` says whether this call
        traced a new program (the engine's compile counter). The same `options` reuse the program."""
        import jaxonomy as jx

        start = _time.perf_counter()
        before = self.compile_count()
        results = jx.simulate(self.diagram, context, (0.0, float(stop_time)), options, recorded_signals=ports)
        outputs = {k: np.asarray(v) for k, v in results.outputs.items()}
        return Run(np.asarray(results.time), outputs, results.stats, _time.perf_counter() - start,
                   self.compile_count() > before, results.event_times)

    def parameter(self, context: DiagramContext, path: str) -> np.ndarray:
        """The value of dynamic parameter `path` in `context` (raises for static or unknown ones)."""
        self.diagram.resolve_parameter_path(path)
        return np.asarray(context.parameters[path])

    def sweep(self, context: DiagramContext, parameter: str, values: Any, stop_time: float,
              ports: dict[str, OutputPort], options=None, grid_points: int = 401) -> Any:
        """One batched run per value of `parameter` (the other values and initial states from `context`).

        The batch is padded to a power of two (at least 8) with copies of the last value, so sweeps of
        5 and 7 values share one program; the answer has the rows asked for."""
        import jaxonomy as jx

        try:
            self.diagram.resolve_parameter_path(parameter)
        except StaticParameterError:
            raise StaticParameterError(
                f"'{parameter}' is static (it shapes the model), so it cannot be swept in one batch; set it and "
                "simulate once per value instead") from None
        ref = np.asarray(context.parameters[parameter])
        batch = np.asarray(values, dtype=float)
        if batch.shape[1:] != ref.shape:
            raise ParameterError(f"'{parameter}' has shape {list(ref.shape)}; give one value of that shape per "
                                 f"sweep point (got values of shape {list(batch.shape[1:])})")
        n = len(batch)
        padded = max(8, 1 << (n - 1).bit_length())
        batch = np.concatenate([batch, np.repeat(batch[-1:], padded - n, axis=0)])
        current = {path: value for path, value in context.parameters.items() if path != parameter}
        view = self.diagram.with_parameters(current)
        initial = {}
        for path, leaf in self._paths.items():
            x = context[leaf.system_id].continuous_state
            if x is not None:
                initial[path] = np.broadcast_to(np.asarray(x), (padded,) + np.shape(x))
        grid = np.linspace(0.0, stop_time, grid_points)
        res = jx.simulate_batch(view, (0.0, stop_time), {parameter: batch}, options, recorded_signals=ports,
                                initial_states=initial, time_grid=grid)
        return np.asarray(res.time), {k: np.asarray(v)[:n] for k, v in res.outputs.items()}

    def linearize(self, context: DiagramContext, inputs: list[str], outputs: list[str],
                  states: dict[str, Any] | None = None, input_values: dict[str, Any] | None = None,
                  time: float = 0.0):
        """`jaxonomy.analysis.linearize` at an operating point: `states` {block: x} replaces continuous
        states, `input_values` {'block.port': u} the opened inputs' values. Returns (inputs, outputs, lin)
        with the ports' canonical names."""
        from ..analysis import linearize

        ins = [self.canonical_input(r) for r in inputs]
        # Outputs name signals as simulate does: 'block.port' or one component 'block.port[i]' (rows of C, D).
        wanted = [signal_component(r) for r in outputs]
        outs = list(dict.fromkeys(self.canonical_output(base) for base, _ in wanted))
        for block, value in (states or {}).items():
            leaf = find_system(self.diagram, block)
            sub = context[leaf.system_id]
            if sub.continuous_state is None:
                raise ParameterError(f"block '{block}' has no continuous state; give states only for blocks "
                                     "with one")
            value = np.asarray(value, dtype=float)
            if value.shape != np.shape(sub.continuous_state):
                raise ParameterError(f"state of '{block}' has shape {list(np.shape(sub.continuous_state))}, got "
                                     f"{list(value.shape)}")
            context = context.with_subcontext(leaf.system_id, sub.with_continuous_state(value))
        context = context.with_time(time)
        u0 = None
        if input_values:
            canonical = {self.canonical_input(k): v for k, v in input_values.items()}
            unknown = set(canonical) - set(ins)
            if unknown:
                raise ParameterError(f"operating point inputs name {sorted(unknown)}, which are not among the "
                                     f"opened inputs {ins}")
            u0 = canonical
        lin = linearize(self.diagram, context, inputs=ins, outputs=outs, u0=u0)
        if all(not index for _, index in wanted) and len(outs) == len(outputs):
            return ins, outs, lin
        return ins, *self._output_rows(context, lin, outs, wanted)

    def _output_rows(self, context: DiagramContext, lin, ports: list[str], wanted: list) -> tuple[list[str], Any]:
        """`lin` with the rows of C and D of each wanted signal, in order (a component is one row; a port
        carrying one value is its own component 0)."""
        shapes = {p: np.shape(find_output_port(self.diagram, p).eval(context)) for p in ports}
        offsets, start = {}, 0
        for p in ports:
            offsets[p] = start
            start += int(np.prod(shapes[p]))
        rows, names = [], []
        for base, index in wanted:
            port = self.canonical_output(base)
            shape, size = shapes[port], int(np.prod(shapes[port]))
            if not index:
                rows += list(range(offsets[port], offsets[port] + size))
                names.append(port)
                continue
            try:
                flat = int(np.ravel_multi_index(index, shape)) if shape else int(np.ravel_multi_index(index, (1,)))
            except ValueError:
                raise ParameterError(f"output '{base}{list(index)}': the port carries shape {list(shape)}; index "
                                     "out of range") from None
            rows.append(offsets[port] + flat)
            names.append(f"{port}[{','.join(map(str, index))}]")
        C, D = np.asarray(lin.C)[rows], np.asarray(lin.D)[rows]
        row_names = tuple(lin.output_names[r] for r in rows) if lin.output_names else ()
        return names, dataclasses.replace(lin, C=C, D=D, output_names=row_names)


class ModelCache:
    """`CompiledModel`s by structure key, at most `size`, the least recently used dropped first."""

    def __init__(self, size: int = 16):
        self.size = size
        self._items: collections.OrderedDict[str, CompiledModel] = collections.OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0  # CompiledModels made (each a new structure)

    def get(self, spec: ModelSpec) -> tuple[CompiledModel, bool]:
        """The compiled model of `spec`'s structure, and whether it was already there."""
        key = structure_key(spec)
        with self._lock:
            model = self._items.get(key)
            if model is not None:
                self._items.move_to_end(key)
                return model, True
        model = CompiledModel(spec)
        with self._lock:
            self.builds += 1
            self._items[model.key] = model
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return model, False

    def __len__(self) -> int:
        return len(self._items)

    def models(self) -> list[CompiledModel]:
        """The kept models, least recently used first."""
        with self._lock:
            return list(self._items.values())
