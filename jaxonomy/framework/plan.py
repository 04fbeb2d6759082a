"""The evaluation plan: a system compiled into flat, sorted evaluation steps.

A root system (a leaf or a diagram) is flattened once into its leaf blocks.
Every leaf input is resolved to its source (a leaf output, an external input
of the root, a fixed value, or nothing), feedthrough edges are sorted
topologically (an algebraic loop is reported here, naming every port), and
the roles the simulator needs -- outputs, time derivatives, discrete updates,
guards and resets -- are plain functions of `(t, states, params, inputs)`.
Tracing them gives straight-line code.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .context import DiagramContext, LeafContext
from .errors import AlgebraicLoopError, BuildError, InputNotConnectedError, ShapeError
from .leaf_system import LeafSystem, PeriodicUpdate, ZeroCrossingEvent
from .ports import OutputPort
from .system_base import SystemBase

__all__ = ["EvaluationPlan", "get_plan", "eval_port", "resolve_deferred_defaults", "Source", "ZeroCrossingEntry"]


@dataclasses.dataclass(frozen=True)
class Source:
    kind: str  # "output", "external", "fixed" or "unconnected"
    leaf: int = -1
    port: int = -1
    value: Any = None


@dataclasses.dataclass(frozen=True)
class ZeroCrossingEntry:
    leaf: int
    event: ZeroCrossingEvent

    @property
    def label(self) -> str:
        return self.event.name


@dataclasses.dataclass(frozen=True)
class PeriodicEntry:
    leaf: int
    update: PeriodicUpdate


def _label(leaf: LeafSystem) -> str:
    return f"{type(leaf).__name__} '{leaf.name}'"


class EvaluationPlan:
    """Flat evaluation steps for one root system. Built by `get_plan`."""

    def __init__(self, root: SystemBase):
        self.root = root
        self.leaves: tuple[LeafSystem, ...] = tuple(root.leaves())
        self.index = {leaf.system_id: i for i, leaf in enumerate(self.leaves)}
        self.paths = self._leaf_paths(root)
        self._parents: dict[int, Any] = {}
        self._walk(root)
        self.sources = [[self._resolve_input(leaf, k) for k in range(len(leaf.input_ports))] for leaf in self.leaves]
        self.root_outputs = [self._resolve_output(port) for port in root.output_ports]
        self.order = self._sort_outputs()
        feeding = self._leaves_feeding_odes()
        self.zero_crossings = [
            ZeroCrossingEntry(i, ev) for i, leaf in enumerate(self.leaves) for ev in leaf._zero_crossings
            if not ev.only_if_feeds_ode or i in feeding
        ]
        self.periodic = [PeriodicEntry(i, up) for i, leaf in enumerate(self.leaves) for up in leaf._periodic
                         if up.callback is not None]
        self.has_continuous = [leaf._continuous is not None for leaf in self.leaves]
        # Leaves that declared an initial-state function (`LeafSystem.declare_initial_state`).
        self.initial_state_leaves = tuple(i for i, leaf in enumerate(self.leaves) if leaf._initial_state_fn is not None)
        self.num_external_inputs = len(root.input_ports)
        # What the simulator keeps between host calls on this plan (`simulation.simulator.HostCache`).
        self.host_cache: Any = None

    # -- structure --------------------------------------------------------------
    @staticmethod
    def _leaf_paths(root: SystemBase) -> list[str]:
        if isinstance(root, LeafSystem):
            return [root.name]
        return list(root.leaf_paths().keys())

    def _walk(self, system: SystemBase) -> None:
        for node in getattr(system, "nodes", ()):
            self._parents[id(node)] = system
            self._walk(node)

    def _resolve_output(self, port: OutputPort) -> tuple[int, int]:
        while not isinstance(port.system, LeafSystem):
            port = port.inner
        return self.index[port.system.system_id], port.index

    def _resolve_input(self, system: SystemBase, k: int) -> Source:
        port = system.input_ports[k]
        while True:
            if system is self.root:
                return Source("external", port=k)
            parent = self._parents[id(system)]
            src = parent.connection_map.get((system, k))
            if src is not None:
                src_system, src_index = src
                leaf, p = self._resolve_output(src_system.output_ports[src_index])
                return Source("output", leaf, p)
            exported = [e for e, (_, targets) in enumerate(parent.exported_inputs)
                        if any(t.system is system and t.index == k for t in targets)]
            if not exported:
                if port.fixed_value is not None:
                    return Source("fixed", value=port.fixed_value)
                return Source("unconnected")
            system, k = parent, exported[0]

    def feedthrough(self, i: int, p: int) -> Sequence[int]:
        ft = self.leaves[i].output_ports[p].feedthrough
        return range(len(self.leaves[i].input_ports)) if ft is None else ft

    def _sort_outputs(self) -> list[tuple[int, int]]:
        nodes = [(i, p) for i, leaf in enumerate(self.leaves) for p in range(len(leaf.output_ports))]
        deps = {}
        for i, p in nodes:
            deps[(i, p)] = [(s.leaf, s.port) for k in self.feedthrough(i, p)
                            if (s := self.sources[i][k]).kind == "output"]
        order, state = [], {}
        for start in nodes:
            if start in state:
                continue
            stack = [(start, iter(deps[start]))]
            state[start] = "open"
            path = [start]
            while stack:
                node, it = stack[-1]
                nxt = next(it, None)
                if nxt is None:
                    stack.pop()
                    path.pop()
                    state[node] = "done"
                    order.append(node)
                elif state.get(nxt) == "open":
                    self._raise_loop(path[path.index(nxt):])
                elif nxt not in state:
                    state[nxt] = "open"
                    path.append(nxt)
                    stack.append((nxt, iter(deps[nxt])))
        return order

    def callback_order(self) -> list[str]:
        """The evaluation order as `"<block path>.<port>"` names: each output after the inputs it
        reads (and so after their sources), then the inputs only states and events read."""
        names: list[str] = []
        listed: set[tuple[int, int]] = set()

        def inputs(i: int, ks) -> None:
            for k in ks:
                if (i, k) not in listed:
                    listed.add((i, k))
                    names.append(f"{self.paths[i]}.{self.leaves[i].input_ports[k].name}")

        for i, p in self.order:
            inputs(i, self.feedthrough(i, p))
            names.append(f"{self.paths[i]}.{self.leaves[i].output_ports[p].name}")
        for i, leaf in enumerate(self.leaves):
            inputs(i, range(len(leaf.input_ports)))
        return names

    def _leaves_feeding_odes(self) -> set[int]:
        """Leaves with an output that reaches an ODE's inputs through direct feedthrough only."""
        stack = [(s.leaf, s.port) for i, leaf in enumerate(self.leaves)
                 if leaf._continuous is not None and leaf._continuous.ode is not None and leaf._continuous.feedthrough
                 for s in self.sources[i] if s.kind == "output"]
        seen: set[tuple[int, int]] = set()
        while stack:
            node = stack.pop()
            if node in seen:
                continue
            seen.add(node)
            stack.extend((s.leaf, s.port) for k in self.feedthrough(*node)
                         if (s := self.sources[node[0]][k]).kind == "output")
        return {i for i, _ in seen}

    def _raise_loop(self, cycle: list[tuple[int, int]]) -> None:
        steps = []
        for i, p in reversed(cycle):
            leaf = self.leaves[i]
            steps.append(f"{self.paths[i]}.{leaf.output_ports[p].name}")
        blocks = sorted({self.paths[i] for i, _ in cycle})
        raise AlgebraicLoopError(
            "Algebraic loop detected: " + " -> ".join(steps + steps[:1])
            + f" (blocks: {', '.join(blocks)}). Every block in the loop passes its input straight to its output; "
            "break the loop with a block that has state (Integrator, UnitDelay, ZeroOrderHold) or remove a connection."
        )

    # -- evaluation -------------------------------------------------------------
    def evaluator(self, t, states, params, ext=(), overrides: dict | None = None) -> "Evaluator":
        """An evaluator at one point. `overrides` `{(leaf, input): value}` feed those
        leaf inputs instead of their sources (opening a loop, as linearize does)."""
        return Evaluator(self, t, states, params, ext, overrides)

    def derivatives(self, t, states, params, ext=()) -> tuple:
        ev = self.evaluator(t, states, params, ext)
        return tuple(ev.time_derivative(i) if self.has_continuous[i] else None for i in range(len(self.leaves)))

    def derivatives_of_context(self, context) -> tuple:
        t, states, params = context_arrays(self, context)
        return self.derivatives(t, states, params, self.fixed_external_inputs())

    def fixed_external_inputs(self) -> tuple:
        values = []
        for port in self.root.input_ports:
            values.append(port.fixed_value if getattr(port, "fixed_value", None) is not None else None)
        return tuple(values)

    def guards(self, t, states, params, ext=()) -> jnp.ndarray:
        if not self.zero_crossings:
            return jnp.zeros((0,))
        ev = self.evaluator(t, states, params, ext)
        values = []
        for entry in self.zero_crossings:
            leaf = self.leaves[entry.leaf]
            g = entry.event.guard(t, states[entry.leaf], *ev.inputs(entry.leaf), **params[entry.leaf])
            values.append(guard_scalar(_label(leaf), entry.label, g))
        return jnp.stack(values)

    def guards_active(self, states) -> jnp.ndarray:
        """Which zero crossings are armed (mode-gated events only when in start_mode)."""
        if not self.zero_crossings:
            return jnp.zeros((0,), dtype=bool)
        active = []
        for entry in self.zero_crossings:
            if entry.event.direction == "none":
                active.append(jnp.asarray(False))
            elif entry.event.start_mode is None:
                active.append(jnp.asarray(True))
            else:
                active.append(states[entry.leaf].mode == entry.event.start_mode)
        return jnp.stack(active)

    def apply_resets(self, t, states, params, ext, triggered) -> tuple:
        """Apply the reset map of every triggered event (inputs seen before any reset)."""
        ev = self.evaluator(t, states, params, ext)
        new_states = list(states)
        for z, entry in enumerate(self.zero_crossings):
            i, event = entry.leaf, entry.event
            old = new_states[i]
            new = old
            if event.reset_map is not None:
                new = event.reset_map(t, old, *ev.inputs(i), **params[i])
                _check_state(self.leaves[i], old, new, f"reset map of '{entry.label}'")
            if event.end_mode is not None:
                new = new.with_mode(event.end_mode)
            new_states[i] = _select(triggered[z], new, old)
        return tuple(new_states)

    def discrete_update(self, t, states, params, ext, due, overrides: dict | None = None) -> tuple:
        """New states after the periodic events flagged in `due` (one bool per entry).

        A tick has two phases, as in Simulink: first every due sample-and-hold
        output computes y[k] = g(x[k], u[k]) (in dependency order, so a chain of
        blocks at one rate sees this tick's values); then every due discrete
        update computes x[k+1] = f(x[k], u[k]) with those new outputs visible. So
        a loop through a delay at one rate has exactly one sample of delay.
        """
        due_caches = {}
        for e, entry in enumerate(self.periodic):
            if entry.update.target != "discrete":
                due_caches[(entry.leaf, entry.update.target)] = (due[e], entry.update)
        ev = Evaluator(self, t, states, params, ext, overrides, due_caches=due_caches)
        new_states = list(states)
        for e, entry in enumerate(self.periodic):
            i, up = entry.leaf, entry.update
            old = new_states[i]
            if up.target == "discrete":
                # Only the discrete state chains between several discrete updates of
                # one block due at once (declaration order), so none is lost.
                seen = dataclasses.replace(states[i], discrete_state=old.discrete_state)
                new = old.with_discrete_state(up.callback(t, seen, *ev.inputs(i), **params[i]))
                new_states[i] = _select(due[e], new, old)
            else:
                new_states[i] = old.with_cached_value(up.target, ev.tick_cache(i, up.target))
        return tuple(new_states)

    def outputs(self, t, states, params, ext, ports: Sequence[tuple[int, int]]) -> list:
        ev = self.evaluator(t, states, params, ext)
        return [ev.output(i, p) for i, p in ports]

    def project(self, t, states) -> tuple:
        new = list(states)
        for i, leaf in enumerate(self.leaves):
            if leaf._project is not None:
                new[i] = states[i].with_continuous_state(leaf._project(states[i].continuous_state))
        return tuple(new)

    def given_initial_states(self, states) -> tuple:
        """Per leaf of `initial_state_leaves`: whether its continuous state in `states` counts as set
        by hand whatever its value (a traced state: the user differentiates or maps over it; or one
        whose shapes differ from the default's). Static, decided before tracing; any other state
        is compared with the block's default inside the program (`initial_states`)."""
        given = []
        for i in self.initial_state_leaves:
            x, default = states[i].continuous_state, self.leaves[i]._continuous.default
            if x is default:
                given.append(False)
                continue
            xs, ds = jax.tree_util.tree_leaves(x), jax.tree_util.tree_leaves(default)
            given.append(len(xs) != len(ds) or any(isinstance(a, jax.core.Tracer) for a in xs)
                         or any(np.shape(a) != np.shape(b) for a, b in zip(xs, ds)))
        return tuple(given)

    def initial_states(self, t, states, params, given: tuple) -> tuple:
        """`states` with each declaring leaf's initial-state function applied (traced JAX):
        `solve` when the leaf's continuous state equals its default, `complete` when it was set
        by hand (it differs, or `given`, from `given_initial_states`, says so); without
        `complete` a hand-set state stays as it is. The comparison is traced, so a default
        context and one with a state set by hand run the same program."""
        new = list(states)
        for i, by_hand in zip(self.initial_state_leaves, given):
            leaf, state, p = self.leaves[i], states[i], params[i]
            solve, complete = leaf._initial_state_fn

            def solved(s, fn=solve, leaf=leaf, p=p):
                out = fn(t, s, **p)
                _check_state(leaf, s, out, "initial-state function")
                return out

            kept = (lambda s: s) if complete is None else (lambda s, fn=complete, leaf=leaf, p=p: solved(s, fn, leaf, p))
            if by_hand:
                new[i] = kept(state)
                continue
            x, default = state.continuous_state, leaf._continuous.default
            differs = jnp.any(jnp.stack([jnp.any(a != b) for a, b in zip(jax.tree_util.tree_leaves(x),
                                                                          jax.tree_util.tree_leaves(default))]))
            new[i] = jax.lax.cond(differs, kept, solved, state)
        return tuple(new)


def guard_scalar(label: str, name: str, g):
    """A guard's value as a float64 scalar; `ShapeError` naming the block if it is not one."""
    g = jnp.asarray(g)
    if g.size != 1:
        raise ShapeError(f"{label}: zero-crossing guard '{name}' must return a scalar, got shape {g.shape}")
    return jnp.reshape(g, ()).astype(jnp.float64)


def _select(flag, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(flag, a, b), new, old)


def _check_state(leaf: LeafSystem, old, new, what: str) -> None:
    from .state import LeafState

    if not isinstance(new, LeafState):
        raise ShapeError(f"{_label(leaf)}: the {what} must return a LeafState (use state.with_continuous_state(...)), "
                         f"got {type(new).__name__}")
    if jax.tree_util.tree_structure(new) != jax.tree_util.tree_structure(old):
        raise ShapeError(f"{_label(leaf)}: the {what} changed the structure of the state")


class Evaluator:
    """Evaluates ports at one point, memoising each output (trace-time only)."""

    def __init__(self, plan: EvaluationPlan, t, states, params, ext, overrides: dict | None = None,
                 due_caches: dict | None = None):
        self.plan, self.t, self.states, self.params, self.ext = plan, t, states, params, ext
        self.overrides = overrides or {}
        # At a tick: {(leaf, cache): (due flag, callback)}; due sample-and-hold outputs
        # then read their new value y[k] instead of the stored one.
        self.due_caches = due_caches or {}
        self.memo: dict[tuple[int, int], Any] = {}
        self._cache_memo: dict[tuple[int, int], Any] = {}
        self._in_progress: set = set()

    def tick_cache(self, i: int, c: int):
        """The value cache `c` of leaf `i` holds after this tick (new if due, else kept)."""
        key = (i, c)
        if key in self._cache_memo:
            return self._cache_memo[key]
        old = self.states[i].cache[c]
        if key not in self.due_caches:
            return old
        if key in self._in_progress:
            leaf = self.plan.leaves[i]
            raise AlgebraicLoopError(
                f"{_label(leaf)}: its sampled output depends on itself within one tick (a discrete loop "
                "without delay); put a UnitDelay in the loop"
            )
        self._in_progress.add(key)
        due, update = self.due_caches[key]
        value = jax.tree_util.tree_map(jnp.asarray, update.callback(self.t, self.states[i],
                                                                    *self.inputs(i, update.feedthrough),
                                                                    **self.params[i]))
        self._in_progress.discard(key)
        if old is not None and jax.tree_util.tree_structure(old) == jax.tree_util.tree_structure(value):
            value = jax.tree_util.tree_map(lambda a, b: jnp.asarray(b, dtype=a.dtype).reshape(a.shape), old, value)
            value = _select(due, value, old)
        self._cache_memo[key] = value
        return value

    def _source_value(self, i: int, k: int):
        if (i, k) in self.overrides:
            return self.overrides[(i, k)]
        src = self.plan.sources[i][k]
        if src.kind == "output":
            return self.output(src.leaf, src.port)
        if src.kind == "fixed":
            return src.value
        if src.kind == "external" and k < len(self.ext) and self.ext[k] is not None:
            return self.ext[k]
        leaf = self.plan.leaves[i]
        port = leaf.input_ports[k]
        raise InputNotConnectedError(
            f"{_label(leaf)}: input {k} ('{port.name}') is not connected; connect it to an output, "
            "or pin it with input_ports[%d].fix_value(value)" % k
        )

    def inputs(self, i: int, which: Sequence[int] | None = None) -> list:
        n = len(self.plan.leaves[i].input_ports)
        wanted = range(n) if which is None else set(which)
        return [self._source_value(i, k) if k in wanted else None for k in range(n)]

    def output(self, i: int, p: int):
        key = (i, p)
        if key in self.memo:
            return self.memo[key]
        # Compute upstream outputs first, iteratively (no deep Python recursion).
        stack = [key]
        while stack:
            node = stack[-1]
            if node in self.memo:
                stack.pop()
                continue
            missing = [(s.leaf, s.port) for k in self.plan.feedthrough(*node)
                       if (s := self.plan.sources[node[0]][k]).kind == "output" and (s.leaf, s.port) not in self.memo]
            if missing:
                stack.extend(missing)
                continue
            stack.pop()
            self.memo[node] = self._call_output(*node)
        return self.memo[key]

    def _call_output(self, i: int, p: int):
        leaf = self.plan.leaves[i]
        port = leaf.output_ports[p]
        if port.callback is None:
            raise BuildError(f"{_label(leaf)}: output {p} ('{port.name}') has no callback; "
                             f"give it one with configure_output_port({p}, callback)")
        if port.cache_index is not None and (i, port.cache_index) in self.due_caches:
            return self.tick_cache(i, port.cache_index)
        inputs = self.inputs(i, self.plan.feedthrough(i, p))
        return port.callback(self.t, self.states[i], *inputs, **self.params[i])

    def time_derivative(self, i: int):
        leaf = self.plan.leaves[i]
        spec = leaf._continuous
        x = self.states[i].continuous_state
        if spec.ode is None:
            return jax.tree_util.tree_map(jnp.zeros_like, x)
        inputs = self.inputs(i) if spec.feedthrough else [None] * len(leaf.input_ports)
        xdot = spec.ode(self.t, self.states[i], *inputs, **self.params[i])
        try:
            same = jax.tree_util.tree_structure(xdot) == jax.tree_util.tree_structure(x) and all(
                jnp.shape(a) == jnp.shape(b) for a, b in zip(jax.tree_util.tree_leaves(xdot), jax.tree_util.tree_leaves(x))
            )
        except Exception:  # pragma: no cover - exotic return types
            same = False
        if not same:
            shapes = jax.tree_util.tree_map(jnp.shape, xdot)
            raise ShapeError(
                f"{_label(leaf)}: the ODE returned shape {shapes}, but the continuous state has shape "
                f"{jax.tree_util.tree_map(jnp.shape, x)}; return one derivative per state"
            )
        return jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, dtype=b.dtype), xdot, x)


# -- plans on systems -----------------------------------------------------------
def get_plan(system: SystemBase) -> EvaluationPlan:
    """The plan of `system`, built once per structure and kept on the system."""
    plan = system._plan_cache.get("plan")
    if plan is None:
        plan = EvaluationPlan(system)
        system._plan_cache["plan"] = plan
    return plan


def context_arrays(plan: EvaluationPlan, context) -> tuple[Any, tuple, tuple]:
    """(time, states, params) of a root context, leaves in plan order."""
    if isinstance(context, LeafContext):
        return context.time, (context.state,), (context.parameters,)
    subs = context.subcontexts
    leaves = plan.leaves
    return (context.time, tuple(subs[l.system_id].state for l in leaves),
            tuple(subs[l.system_id].parameters for l in leaves))


def context_from_arrays(plan: EvaluationPlan, template, t, states, params=None):
    """A root context like `template` holding `t` and `states`."""
    if isinstance(template, LeafContext):
        return LeafContext(template.owning_system, t, states[0],
                           dict(template.parameters if params is None else params[0]))
    subs = {}
    for n, leaf in enumerate(plan.leaves):
        old = template.subcontexts[leaf.system_id]
        subs[leaf.system_id] = LeafContext(leaf, t, states[n], dict(old.parameters if params is None else params[n]))
    return DiagramContext(template.owning_system, t, subs)


def eval_port(port, context) -> Any:
    """Value of an output port (of any block in the context's root) at `context`."""
    root = context.owning_system
    plan = get_plan(root)
    inner = port
    while not isinstance(inner.system, LeafSystem):
        inner = inner.inner
    if inner.system.system_id not in plan.index:
        raise BuildError(f"port {port.name} of '{port.system.name}' is not part of '{root.name}'")
    t, states, params = context_arrays(plan, context)
    return plan.outputs(t, states, params, plan.fixed_external_inputs(),
                        [(plan.index[inner.system.system_id], inner.index)])[0]


def eval_input_port(port, context) -> Any:
    """Value an input port of a leaf block (or an exported diagram input) sees at `context`."""
    root = context.owning_system
    plan = get_plan(root)
    system = port.system
    if not isinstance(system, LeafSystem):
        _, targets = system.exported_inputs[port.index]
        return eval_input_port(targets[0], context)
    if system.system_id not in plan.index:
        raise BuildError(f"port {port.name} of '{system.name}' is not part of '{root.name}'; pass the root context")
    t, states, params = context_arrays(plan, context)
    i = plan.index[system.system_id]
    return plan.evaluator(t, states, params, plan.fixed_external_inputs()).inputs(i, (port.index,))[port.index]


def resolve_deferred_defaults(root: SystemBase, context, external_inputs: Sequence | None = None):
    """Fill state defaults that take the shape of a block's inputs.

    Discrete states declared with a callable default, and sample-and-hold caches
    without a default, are given zeros of the right shape by evaluating the
    diagram abstractly (`jax.eval_shape`), a few passes for chains of them.
    `external_inputs` (values or shape-dtype structs) stand in for the root's
    inputs; by default their fixed values.
    """
    plan = get_plan(root)
    t, states, params = context_arrays(plan, context)
    pending = _pending(plan, states)
    if not pending:
        return context
    ext = plan.fixed_external_inputs() if external_inputs is None else tuple(
        None if v is None else jnp.zeros(jnp.shape(v), jnp.result_type(v)) for v in external_inputs)

    def item(key, trial_states, trial_params):
        i, what = key
        leaf = plan.leaves[i]
        ev = plan.evaluator(t, trial_states, trial_params, ext)
        if what == "discrete":
            return leaf._discrete_default(*ev.inputs(i))
        spec = leaf._caches[int(what[5:])]
        if callable(spec.default):
            return spec.default(*ev.inputs(i))
        return spec.callback(t, trial_states[i], *ev.inputs(i), **trial_params[i])

    def same(a, b) -> bool:
        return jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b) and all(
            x.shape == y.shape and x.dtype == y.dtype
            for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))

    # Each item separately, a few passes: an item whose upstream deferred state is
    # still a placeholder may fail to evaluate; it is retried once that one is known.
    resolved: dict = {}
    errors: dict = {}
    for _ in range(len(pending) + 2):
        trial = _with_placeholders(plan, states, resolved)
        new = {}
        for key in pending:
            try:
                shaped = jax.eval_shape(lambda st, pr: item(key, st, pr), trial, params)
            except InputNotConnectedError:
                raise
            except Exception as exc:  # noqa: BLE001 - retried next pass, reported if it persists
                errors[key] = exc
                continue
            errors.pop(key, None)
            new[key] = jax.tree_util.tree_map(lambda sd: jnp.zeros(sd.shape, sd.dtype), shaped)
        stable = len(new) == len(pending) and all(k in resolved and same(new[k], resolved[k]) for k in new)
        resolved.update(new)
        if stable:
            break
    if errors:
        key, exc = next(iter(errors.items()))
        raise BuildError(f"{_label(plan.leaves[key[0]])}: cannot size its state from its inputs: {exc}") from exc
    # Shapes are settled: one concrete pass gives the values the defaults return.
    trial = _with_placeholders(plan, states, resolved)
    resolved = {k: jax.tree_util.tree_map(lambda v, r: jnp.asarray(v, r.dtype).reshape(r.shape),
                                          item(k, trial, params), resolved[k]) for k in resolved}
    states = _with_placeholders(plan, states, resolved)
    return context_from_arrays(plan, context, t, states, params)


def _pending(plan: EvaluationPlan, states) -> list:
    out = []
    for i, leaf in enumerate(plan.leaves):
        if callable(leaf._discrete_default):
            out.append((i, "discrete"))
        for c, spec in enumerate(leaf._caches):
            if spec.default is None or callable(spec.default):
                out.append((i, f"cache{c}"))  # one key type: eval_shape sorts dict keys
    return out


def _with_placeholders(plan: EvaluationPlan, states, resolved) -> tuple:
    new = list(states)
    for i, leaf in enumerate(plan.leaves):
        s = new[i]
        if callable(leaf._discrete_default):
            s = dataclasses.replace(s, discrete_state=resolved.get((i, "discrete"), jnp.zeros((), jnp.float64)))
        cache = list(s.cache)
        for c, spec in enumerate(leaf._caches):
            if spec.default is None or callable(spec.default):
                cache[c] = resolved.get((i, f"cache{c}"), jnp.zeros((), jnp.float64))
        new[i] = dataclasses.replace(s, cache=tuple(cache))
    return tuple(new)


def flat_mass_matrix(plan: EvaluationPlan, states) -> np.ndarray | None:
    """Block-diagonal mass matrix of the flattened continuous state, or None."""
    if not any(leaf.has_mass_matrix for leaf in plan.leaves):
        return None
    blocks = []
    for i, leaf in enumerate(plan.leaves):
        if not plan.has_continuous[i]:
            continue
        n = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(states[i].continuous_state))
        declared = leaf._continuous.mass_matrix  # None: identity
        blocks.append(declared if declared is not None else np.eye(n))
    import scipy.linalg

    return scipy.linalg.block_diag(*blocks)
