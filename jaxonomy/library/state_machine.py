"""Finite state machines written as strings: `StateMachineBuilder` and `StateMachine`.

Guards (`"temp < 19"`) and actions (`"heater = 1"`) are strings parsed by the
whitelist parser of `expression` (numbers, names, arithmetic, comparisons,
boolean operators and the math functions in `FUNCTIONS`); an action is one
assignment `name = expression`. Nothing is passed to `eval` or `exec`.

Ports. The inputs are the free names of every guard and action, minus the
assigned names, sorted alphabetically (connect a `Clock` to an input `t` for
time). The outputs are `active_state` (the index of the active state, in the
order the states were added) followed by the assigned names, sorted. Assigned
names start at 0.0.

Semantics. Transitions out of a state are tried in the order they were added;
the first whose guard holds is taken, running the source's `on_exit`, the
transition's actions, then the destination's `on_entry`. The initial state's
`on_entry` runs at t0.

- `time_mode="discrete"`: the machine executes every `dt` from t0 (the first
  tick only enters the initial state). Its outputs at a tick show the result
  of that tick, so they read the inputs at the tick (direct feedthrough).
- `time_mode="agnostic"`: each guard must be one comparison `a > b` (or `>=`,
  `<`, `<=`, `==`); it becomes the zero-crossing event `a - b`, located by the
  solver, armed only while its source state is active.

```python
sm = StateMachineBuilder()
sm.add_state("off")
sm.add_state("on")
sm.set_initial_state("off")
sm.add_transition("off", "on", guard="temp < 19", actions=["heater = 1"])
sm.add_transition("on", "off", guard="temp > 21", actions=["heater = 0"])
block = sm.build(name="thermostat")  # input 'temp'; outputs 'active_state', 'heater'
```
"""

from __future__ import annotations

import ast
import dataclasses
from typing import Any, Callable, NamedTuple, Sequence

import jax.numpy as jnp

from ..framework.errors import BuildError, ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from .discrete import check_period
from .expression import CONSTANTS, FUNCTIONS, ExpressionError, check_formula_text, parse_expression

__all__ = ["StateMachineBuilder", "StateMachine", "StateMachineData", "StateData", "TransitionData"]

ACTIVE_STATE = "active_state"
TIME_MODES = ("agnostic", "discrete")
# Zero-crossing direction of `a - b` for a comparison that becomes true.
_DIRECTIONS = {
    ast.Gt: "negative_then_non_negative", ast.GtE: "negative_then_non_negative",
    ast.Lt: "positive_then_non_positive", ast.LtE: "positive_then_non_positive",
    ast.Eq: "crosses_zero",
}


@dataclasses.dataclass(frozen=True)
class StateData:
    name: str
    on_entry: tuple[str, ...] = ()
    on_exit: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class TransitionData:
    src: str
    dst: str
    guard: str
    actions: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class StateMachineData:
    """What a `StateMachineBuilder` collected: states in order, transitions in priority order."""

    states: tuple[StateData, ...]
    transitions: tuple[TransitionData, ...]
    initial_state: str


def _require_string(method: str, what: str, value: Any) -> str:
    if callable(value):
        raise TypeError(f"StateMachineBuilder.{method}: {what} must be a string such as 'x > 1' or 'y = 2 * u', "
                        f"got the callable {value!r}; write it as an expression string")
    if not isinstance(value, str):
        raise TypeError(f"StateMachineBuilder.{method}: {what} must be a string, got {type(value).__name__} "
                        f"{value!r}")
    return value


def _string_tuple(method: str, what: str, value: Any) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str) or callable(value):
        value = [value]
    return tuple(_require_string(method, what, v) for v in value)


class StateMachineBuilder:
    """Collects states and transitions, then `build()`s a `StateMachine` block."""

    def __init__(self) -> None:
        self._states: dict[str, StateData] = {}
        self._transitions: list[TransitionData] = []
        self._initial: str | None = None

    def add_state(self, name: str, parent: str | None = None, on_entry: Sequence[str] | str | None = None,
                  on_exit: Sequence[str] | str | None = None) -> str:
        """Add a state; `on_entry`/`on_exit` are action strings. Returns `name`."""
        if not isinstance(name, str) or not name:
            raise BuildError(f"StateMachineBuilder.add_state: the state name must be a non-empty string, got {name!r}")
        if name in self._states:
            raise BuildError(f"StateMachineBuilder.add_state: state '{name}' already exists; choose another name")
        if parent is not None:
            raise BuildError(f"StateMachineBuilder.add_state: state '{name}' has parent={parent!r}, but hierarchical "
                             "states are not supported yet; add it as a top-level state (parent=None)")
        self._states[name] = StateData(name, _string_tuple("add_state", "on_entry", on_entry),
                                       _string_tuple("add_state", "on_exit", on_exit))
        return name

    def set_initial_state(self, name: str) -> None:
        self._check_state("set_initial_state", name)
        self._initial = name

    def add_transition(self, src: str, dst: str, guard: str, actions: Sequence[str] | None = None) -> None:
        """A transition `src -> dst` taken when `guard` holds; earlier transitions have priority."""
        self._check_state("add_transition", src)
        self._check_state("add_transition", dst)
        guard = _require_string("add_transition", "guard", guard)
        self._transitions.append(TransitionData(src, dst, guard, _string_tuple("add_transition", "actions", actions)))

    def _check_state(self, method: str, name: str) -> None:
        if name not in self._states:
            known = ", ".join(repr(s) for s in self._states) or "none yet"
            raise BuildError(f"StateMachineBuilder.{method}: unknown state {name!r}; add it with add_state first "
                             f"(states: {known})")

    def data(self) -> StateMachineData:
        if not self._states:
            raise BuildError("StateMachineBuilder.build: the machine has no states; call add_state first")
        if self._initial is None:
            raise BuildError("StateMachineBuilder.build: no initial state; call set_initial_state(name) with one of "
                             + ", ".join(repr(s) for s in self._states))
        return StateMachineData(tuple(self._states.values()), tuple(self._transitions), self._initial)

    def build(self, name: str = "state_machine", time_mode: str = "agnostic", dt: float | None = None
              ) -> "StateMachine":
        return StateMachine(self.data(), dt=dt, time_mode=time_mode, name=name)


# -- parsing --------------------------------------------------------------------
def _parse(text: str, mode: str, where: str) -> ast.AST:
    check_formula_text(text, where)
    try:
        return ast.parse(text.strip(), mode=mode)
    except SyntaxError as exc:
        raise ExpressionError(f"{where}: {text!r} does not parse: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError) as exc:
        raise ExpressionError(f"{where}: {text[:80]!r} cannot be parsed ({type(exc).__name__}); simplify it") from None


def _free_names(tree: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)
            and n.id not in FUNCTIONS and n.id not in CONSTANTS}


def _split_action(text: str, where: str) -> tuple[str, str, ast.AST]:
    """(target, right-hand side text, right-hand side tree) of `name = expression`."""
    tree = _parse(text, "exec", where)
    body = tree.body
    if (len(body) != 1 or not isinstance(body[0], ast.Assign) or len(body[0].targets) != 1
            or not isinstance(body[0].targets[0], ast.Name)):
        raise ExpressionError(f"{where}: action {text!r} must be one assignment 'name = expression', such as "
                              "'heater = 1'")
    rhs = ast.get_source_segment(text.strip(), body[0].value)
    return body[0].targets[0].id, rhs, body[0].value


class _Transition(NamedTuple):
    src: int
    dst: int
    guard: Callable
    chain: tuple  # ((target, compiled), ...): on_exit, actions, on_entry
    crossing: tuple | None  # (lhs, rhs, direction) in agnostic mode


class SMState(NamedTuple):
    """Discrete state of a `StateMachine`."""

    active: Any  # index of the active state (int64)
    entered: Any  # the initial state has been entered
    values: Any  # {assigned name: value}


def _example_data() -> StateMachineData:
    sm = StateMachineBuilder()
    sm.add_state("off")
    sm.add_state("on")
    sm.set_initial_state("off")
    sm.add_transition("off", "on", guard="temp < 19", actions=["heater = 1"])
    sm.add_transition("on", "off", guard="temp > 21", actions=["heater = 0"])
    return sm.data()


def _truthy(value):
    value = jnp.asarray(value)
    return value if value.dtype == jnp.bool_ else value != 0


@block_info(
    category="logic",
    summary="Finite state machine with string guards and actions, built by StateMachineBuilder.",
    description=(
        "States and transitions from a StateMachineBuilder. Inputs are the free names of the guards and actions "
        "(minus assigned names), outputs 'active_state' then the assigned names, each sorted alphabetically. "
        "Transitions are tried in insertion order; actions run on_exit, transition actions, on_entry. "
        "time_mode 'discrete' executes every dt; 'agnostic' turns each comparison guard into a located "
        "zero-crossing event."
    ),
    parameters={
        "sm_data": ParamDoc("States, transitions and the initial state (StateMachineBuilder.data()).",
                            type="StateMachineData"),
        "dt": ParamDoc("Period of the discrete mode; None in agnostic mode.", unit="s"),
        "time_mode": ParamDoc("How transitions are evaluated.", choices=TIME_MODES),
    },
    inputs=[PortDoc("{input}", "A free name of the guards and actions.")],
    outputs=[PortDoc(ACTIVE_STATE, "Index of the active state (order of add_state).", shape="()"),
             PortDoc("{output}", "An assigned name; 0.0 until first assigned.", shape="()")],
    differentiable=False,
    example="StateMachineBuilder() ... .build(time_mode='discrete', dt=0.1)",
    example_args={"sm_data": _example_data(), "time_mode": "discrete", "dt": 0.1},
    mcp=False,
)
class StateMachine(LeafSystem):
    def __init__(self, sm_data: StateMachineData, dt: float | None = None, time_mode: str = "agnostic", **kwargs):
        super().__init__(**kwargs)
        label = f"StateMachine '{self.name}'"
        if not isinstance(sm_data, StateMachineData):
            raise ParameterError(f"{label}: sm_data must come from StateMachineBuilder.data(), got "
                                 f"{type(sm_data).__name__}")
        if time_mode not in TIME_MODES:
            raise ParameterError(f"{label}: time_mode={time_mode!r} is not one of {list(TIME_MODES)}")
        if time_mode == "discrete":
            if dt is None:
                raise ParameterError(f"{label}: time_mode='discrete' needs a period dt=...")
            dt = check_period(self, "dt", dt)
        elif dt is not None:
            raise ParameterError(f"{label}: dt={dt!r} is only used with time_mode='discrete'; omit it or switch mode")
        self.declare_static_parameters(time_mode=time_mode, dt=dt)
        self._data = sm_data
        self._index = {s.name: i for i, s in enumerate(sm_data.states)}

        # Names first (ports depend on every string), then compile against them.
        actions = {}  # text -> (target, rhs text, tree)
        free: set[str] = set()
        for s in sm_data.states:
            for text in s.on_entry + s.on_exit:
                actions[text] = _split_action(text, f"{label}: state '{s.name}'")
        guards = {}
        for tr in sm_data.transitions:
            where = f"{label}: transition {tr.src!r} -> {tr.dst!r}"
            guards[tr] = _parse(tr.guard, "eval", where)
            free |= _free_names(guards[tr])
            for text in tr.actions:
                actions[text] = _split_action(text, where)
        assigned = sorted({target for target, _, _ in actions.values()})
        for _, _, tree in actions.values():
            free |= _free_names(tree)
        inputs = sorted(free - set(assigned))
        if ACTIVE_STATE in assigned or ACTIVE_STATE in inputs:
            raise ParameterError(f"{label}: the name '{ACTIVE_STATE}' is reserved for the active-state output; "
                                 "rename that variable")
        names = set(inputs) | set(assigned)
        compiled = {text: (target, parse_expression(rhs, names, f"{label}: action {text!r}"))
                    for text, (target, rhs, _) in actions.items()}
        self._inputs, self._outputs = inputs, assigned
        states = {s.name: s for s in sm_data.states}
        transitions = []
        for tr in sm_data.transitions:
            where = f"{label}: transition {tr.src!r} -> {tr.dst!r}"
            guard = parse_expression(tr.guard, names, f"{where} guard")
            crossing = self._crossing(tr, guards[tr], names, where) if time_mode == "agnostic" else None
            chain = tuple(compiled[a] for a in states[tr.src].on_exit + tr.actions + states[tr.dst].on_entry)
            transitions.append(_Transition(self._index[tr.src], self._index[tr.dst], guard, chain, crossing))
        self._transitions = transitions
        initial = self._index[sm_data.initial_state]
        self._initial = initial
        self._entry = tuple(compiled[a] for a in states[sm_data.initial_state].on_entry)

        for name in inputs:
            self.declare_input_port(name)
        x0 = SMState(jnp.asarray(initial, jnp.int64), jnp.asarray(False),
                     {name: jnp.zeros(()) for name in assigned})
        self.declare_discrete_state(default_value=x0)
        if time_mode == "discrete":
            self._declare_discrete(dt, x0)
        else:
            self._declare_agnostic(x0)

    # -- building ----------------------------------------------------------------
    @staticmethod
    def _crossing(tr: TransitionData, tree: ast.Expression, names, where: str):
        body = tree.body
        if not isinstance(body, ast.Compare) or len(body.ops) != 1:
            raise ExpressionError(
                f"{where}: guard {tr.guard!r} must be a single comparison such as 'x > 1' in time_mode='agnostic' "
                "(it becomes a zero-crossing event); use time_mode='discrete' with a dt for boolean combinations "
                "and other guards")
        direction = _DIRECTIONS.get(type(body.ops[0]))
        if direction is None:
            raise ExpressionError(f"{where}: guard {tr.guard!r}: '!=' cannot be located as a zero crossing; use "
                                  "'<', '<=', '>', '>=' or '==', or time_mode='discrete'")
        text = tr.guard.strip()
        lhs = parse_expression(ast.get_source_segment(text, body.left), names, f"{where} guard")
        rhs = parse_expression(ast.get_source_segment(text, body.comparators[0]), names, f"{where} guard")
        return lhs, rhs, direction

    def _declare_discrete(self, dt: float, x0: SMState) -> None:
        self.declare_output_port(lambda t, s, *u, **p: self._step(s, u).active, period=dt, offset=0.0,
                                 name=ACTIVE_STATE, default_value=x0.active, requires_inputs=True)
        for name in self._outputs:
            self.declare_output_port(lambda t, s, *u, _n=name, **p: self._step(s, u).values[_n], period=dt,
                                     offset=0.0, name=name, default_value=x0.values[name], requires_inputs=True)
        self.declare_periodic_update(lambda t, s, *u, **p: self._step(s, u), period=dt, offset=0.0)

    def _declare_agnostic(self, x0: SMState) -> None:
        self.declare_default_mode(self._initial)
        self.declare_output_port(lambda t, s, *u, **p: s.discrete_state.active, name=ACTIVE_STATE,
                                 requires_inputs=False)
        for name in self._outputs:
            self.declare_output_port(lambda t, s, *u, _n=name, **p: s.discrete_state.values[_n], name=name,
                                     requires_inputs=False)
        self.declare_periodic_update(self._enter_initial, period=float("inf"), offset=0.0)
        for k, tr in enumerate(self._transitions):
            lhs, rhs, direction = tr.crossing
            self.declare_zero_crossing(
                lambda t, s, *u, _l=lhs, _r=rhs, **p: jnp.asarray(_l(self._env(s, u)) - _r(self._env(s, u)), float),
                lambda t, s, *u, _tr=tr, **p: self._take(s, u, _tr),
                start_mode=tr.src, direction=direction,
                name=f"{self._data.transitions[k].src}->{self._data.transitions[k].dst}#{k}")

    # -- execution ---------------------------------------------------------------
    def _env(self, state, inputs, values=None) -> dict:
        env = dict(state.discrete_state.values if values is None else values)
        env.update(zip(self._inputs, inputs))
        return env

    def _run(self, chain, values: dict, state, inputs) -> dict:
        values = dict(values)
        for target, fn in chain:
            values[target] = jnp.reshape(jnp.asarray(fn(self._env(state, inputs, values)), float), ())
        return values

    def _step(self, state, inputs) -> SMState:
        """The state after one discrete execution: enter the initial state, or take the first enabled transition."""
        active, entered, values = state.discrete_state
        entry = self._run(self._entry, values, state, inputs)
        new_active, new_values, done = active, values, jnp.asarray(False)
        env = self._env(state, inputs)
        for tr in self._transitions:
            fire = ~done & (active == tr.src) & _truthy(tr.guard(env))
            taken = self._run(tr.chain, values, state, inputs)
            new_values = {k: jnp.where(fire, taken[k], v) for k, v in new_values.items()}
            new_active = jnp.where(fire, tr.dst, new_active)
            done = done | fire
        values = {k: jnp.where(entered, new_values[k], entry[k]) for k in values}
        return SMState(jnp.asarray(jnp.where(entered, new_active, active), jnp.int64), jnp.asarray(True), values)

    def _enter_initial(self, time, state, *inputs, **params) -> SMState:
        active, entered, values = state.discrete_state
        entry = self._run(self._entry, values, state, inputs)
        return SMState(active, jnp.asarray(True), {k: jnp.where(entered, values[k], entry[k]) for k in values})

    def _take(self, state, inputs, tr: _Transition):
        # An earlier transition of this event round may have left the source already: then do nothing.
        active, entered, values = state.discrete_state
        fire = state.mode == tr.src
        taken = self._run(tr.chain, values, state, inputs)
        new = SMState(jnp.asarray(jnp.where(fire, tr.dst, active), jnp.int64), entered,
                      {k: jnp.where(fire, taken[k], v) for k, v in values.items()})
        return state.with_discrete_state(new).with_mode(jnp.where(fire, tr.dst, state.mode))
