"""Logic blocks: comparisons, boolean operators, switches, relays, truth tables.

Blocks whose output jumps when a continuous input crosses a level (Comparator,
Relay, Switch, IfThenElse, MultiPortSwitch) keep the current branch in a
discrete state that changes only at their own events: a one-shot update at t0
sets it from the inputs, and a zero crossing at the level resets it. Between
events the output is a smooth function of the inputs, so no solver step ever
straddles a switch (a step that did would fail its error test over and over);
the switch happens exactly at the located crossing, in either direction.
Purely boolean blocks (LogicalOperator, LogicalReduce, TruthTable) change only
when their inputs do, which the upstream blocks already locate.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import raise_block_error as _fail

__all__ = [
    "Comparator",
    "LogicalOperator",
    "LogicalReduce",
    "Relay",
    "Switch",
    "MultiPortSwitch",
    "IfThenElse",
    "TruthTable",
    "TruthTableBuilder",
    "EdgeDetection",
]


def _choice(block: LeafSystem, name: str, value, choices: Sequence[str]) -> str:
    key = value.lower() if isinstance(value, str) else value
    if key not in choices:
        _fail(block, f"{name}={value!r} is not one of {list(choices)}")
    return key


def _level_guard(d):
    """A scalar that crosses zero whenever any element of d does: prod(sign(d)) * min(|d|).

    It is continuous in d, equal to d for a scalar, and 0 while an element is 0."""
    d = jnp.ravel(jnp.asarray(d, dtype=jnp.float64))
    if d.size == 1:
        return d[0]
    return jnp.prod(jnp.sign(d)) * jnp.min(jnp.abs(d))


def _change_guard(value):
    """A scalar that changes whenever any element of a boolean or integer array does."""
    v = jnp.ravel(jnp.asarray(value).astype(jnp.float64))
    weights = 2.0 ** (jnp.arange(v.size) % 52)
    return jnp.sum(v * weights)


class _Latch(NamedTuple):
    """The latched branch of a switching block."""

    ready: Any  # False until set (the output then follows the inputs directly)
    value: Any  # the latched branch: a boolean array, or an index


def _branch(latch, live):
    """The latched branch, or the live one while unset."""
    if not isinstance(latch, _Latch):
        # Shape inference of deferred defaults passes a scalar placeholder state in its first pass.
        return live
    return jnp.where(latch.ready, latch.value, live)


def _latch_at_event(latch: _Latch, d, live):
    """The branch after a level crossing. Elements sitting exactly on the level (d == 0, where
    the comparison is ambiguous) are the ones that crossed: they flip. The rest take the live value."""
    value = jnp.where((d == 0) & latch.ready, ~latch.value, live)
    return _Latch(latch.ready | jnp.all(d != 0), value)


def _latch_at_start(d, live):
    """The branch at t0; it stays live (unset) if an element starts exactly on the level."""
    return _Latch(jnp.all(d != 0), live)


def _declare_start_update(block: LeafSystem, callback) -> None:
    # A one-shot update at t0 (relative time, so it fires whatever t0 is).
    block.declare_periodic_update(callback, period=float("inf"), offset=0.0)


_COMPARE = {
    ">": jnp.greater, ">=": jnp.greater_equal, "<": jnp.less, "<=": jnp.less_equal,
}
_OPERATORS = (">", ">=", "<", "<=", "==", "!=")


@block_info(
    category="logic",
    summary="Compares two inputs: y = in_0 <operator> in_1 (boolean).",
    description=(
        "operator is one of '>', '>=', '<', '<=', '==', '!=' (default '>='). '==' and '!=' use a tolerance: "
        "in_0 == in_1 when |in_0 - in_1| <= atol + rtol * |in_1|. The result is latched and changes only at "
        "the zero crossing of the comparison level, so the solver stops exactly where the output changes, in "
        "either direction; for arrays the event fires when any element changes."
    ),
    parameters={
        "atol": "Absolute tolerance of '==' and '!=' (dynamic).",
        "rtol": "Relative tolerance of '==' and '!=' (dynamic).",
        "operator": ParamDoc("The comparison (default '>=').", choices=_OPERATORS, type="str"),
    },
    inputs=[PortDoc("in_0", "Left operand x."), PortDoc("in_1", "Right operand y.")],
    outputs=[PortDoc("out_0", "x <operator> y (bool), broadcast over the inputs.")],
    differentiable=False,
    example="Comparator(operator='>')",
)
class Comparator(LeafSystem):
    def __init__(self, atol=1e-5, rtol=1e-8, operator=None, **kwargs):
        super().__init__(**kwargs)
        self.operator = ">=" if operator is None else _choice(self, "operator", operator, _OPERATORS)
        for name, value in (("atol", atol), ("rtol", rtol)):
            if np.ndim(resolve(value)) == 0 and float(resolve(value)) < 0:
                _fail(self, f"{name}={value!r} must be non-negative")
            self.declare_dynamic_parameter(name, value)
        self.declare_static_parameter("operator", self.operator)
        self.declare_input_port()
        self.declare_input_port()
        self.declare_discrete_state(default_value=lambda x, y: _Latch(
            jnp.asarray(False), jnp.zeros(jnp.broadcast_shapes(jnp.shape(x), jnp.shape(y)), dtype=bool)))
        _declare_start_update(self, lambda time, state, x, y, **p: _latch_at_start(self._level(x, y, p),
                                                                                    self._live(x, y, p)))
        self.declare_output_port(self._output, requires_inputs=True)
        self.declare_zero_crossing(self._guard, self._reset, direction="crosses_zero", name="level")

    def _level(self, x, y, p):
        """Signed distance to the switching level, element-wise."""
        x, y = jnp.asarray(x), jnp.asarray(y)
        if self.operator in _COMPARE:
            d = x - y
        else:  # negative inside the tolerance band, positive outside
            d = jnp.abs(x - y) - (p["atol"] + p["rtol"] * jnp.abs(y))
        return jnp.broadcast_to(d, jnp.broadcast_shapes(jnp.shape(x), jnp.shape(y)))

    def _live(self, x, y, p):
        if self.operator in _COMPARE:
            return jnp.broadcast_to(_COMPARE[self.operator](x, y), jnp.shape(self._level(x, y, p)))
        inside = self._level(x, y, p) <= 0
        return inside if self.operator == "==" else ~inside

    def _output(self, time, state, x, y, **p):
        return _branch(state.discrete_state, self._live(x, y, p))

    def _guard(self, time, state, x, y, **p):
        return _level_guard(self._level(x, y, p))

    def _reset(self, time, state, x, y, **p):
        latch = _latch_at_event(state.discrete_state, self._level(x, y, p), self._live(x, y, p))
        return state.with_discrete_state(latch)


_LOGIC = {
    "and": jnp.logical_and, "or": jnp.logical_or, "xor": jnp.logical_xor,
    "nand": lambda a, b: ~jnp.logical_and(a, b), "nor": lambda a, b: ~jnp.logical_or(a, b),
    "xnor": lambda a, b: ~jnp.logical_xor(a, b),
    "not": jnp.logical_not,  # one input (Jaxonomy 3.1's LogicalOperator('not'))
}


@block_info(
    category="logic",
    summary="A boolean operator of two inputs (one for 'not').",
    description="Inputs are taken as booleans (non-zero is true). function is and, or, xor, nand, nor or xnor "
                "of two inputs, or not of one input.",
    parameters={"function": ParamDoc("The operator.", choices=tuple(_LOGIC))},
    inputs=[PortDoc("in_0", "Operand a."), PortDoc("in_1", "Operand b (no such input for 'not').")],
    outputs=[PortDoc("out_0", "function(a, b) (bool).")],
    differentiable=False,
    example="LogicalOperator('xor')",
    example_args={"function": "and"},
)
class LogicalOperator(LeafSystem):
    def __init__(self, function, **kwargs):
        super().__init__(**kwargs)
        self.function = _choice(self, "function", function, tuple(_LOGIC))
        self.declare_static_parameter("function", self.function)
        fn = _LOGIC[self.function]
        self.declare_input_port()
        if self.function == "not":
            self.declare_output_port(lambda time, state, a, **p: fn(jnp.asarray(a).astype(bool)),
                                     requires_inputs=True)
            return
        self.declare_input_port()
        self.declare_output_port(
            lambda time, state, a, b, **p: fn(jnp.asarray(a).astype(bool), jnp.asarray(b).astype(bool)),
            requires_inputs=True)


@block_info(
    category="logic",
    summary="Reduces a boolean array with any or all.",
    parameters={
        "function": ParamDoc("The reduction.", choices=("any", "all")),
        "axis": ParamDoc("Axis to reduce over; None reduces over every element.", type="int"),
    },
    inputs=[PortDoc("in_0", "Array, taken as booleans.")],
    outputs=[PortDoc("out_0", "any(u) or all(u) along axis (bool).")],
    differentiable=False,
    example="LogicalReduce('all')",
    example_args={"function": "any"},
)
class LogicalReduce(LeafSystem):
    def __init__(self, function, axis=None, **kwargs):
        super().__init__(**kwargs)
        self.function = _choice(self, "function", function, ("any", "all"))
        axis = resolve(axis)
        if axis is not None and (isinstance(axis, bool) or not isinstance(axis, (int, np.integer))):
            _fail(self, f"axis={axis!r} must be an integer or None")
        self.axis = None if axis is None else int(axis)
        self.declare_static_parameters(function=self.function, axis=self.axis)
        self.declare_input_port()
        fn = jnp.any if self.function == "any" else jnp.all
        self.declare_output_port(lambda time, state, u, **p: fn(jnp.asarray(u).astype(bool), axis=self.axis),
                                 requires_inputs=True)


# Relay states. BAND: initialised inside the band (outputs initial_state); START: before the t0 update.
_OFF, _ON, _BAND, _START = 0, 1, 2, 3


@block_info(
    category="logic",
    summary="A relay with hysteresis: switches on above on_threshold, off below off_threshold.",
    description=(
        "The output is on_value once the input rises to on_threshold and stays so until it falls to "
        "off_threshold, then off_value until it rises to on_threshold again. Both switches are zero-crossing "
        "events that change the relay's state, so the solver stops exactly at each and the output is constant "
        "in between. At t0 the state is on above on_threshold, off below off_threshold, and in between the "
        "output is initial_state until the first switch. All parameters are dynamic; the input is a scalar."
    ),
    parameters={
        "on_threshold": "Input level at which the relay switches on (>= off_threshold).",
        "off_threshold": "Input level at which the relay switches off.",
        "on_value": "Output while on.",
        "off_value": "Output while off.",
        "initial_state": "Output while the input starts between the thresholds.",
    },
    inputs=[PortDoc("in_0", "Input u.", shape="scalar")],
    outputs=[PortDoc("out_0", "on_value or off_value (initial_state before the first switch).")],
    differentiable=True,
    example="Relay(on_threshold=0.5, off_threshold=-0.5, on_value=1.0, off_value=0.0, initial_state=0.0)",
    example_args={"on_threshold": 0.5, "off_threshold": -0.5, "on_value": 1.0, "off_value": 0.0,
                  "initial_state": 0.0},
)
class Relay(LeafSystem):
    def __init__(self, on_threshold, off_threshold, on_value, off_value, initial_state, **kwargs):
        super().__init__(**kwargs)
        on, off = resolve(on_threshold), resolve(off_threshold)
        if np.ndim(on) == 0 and np.ndim(off) == 0 and float(off) > float(on):
            _fail(self, f"off_threshold={off_threshold!r} is above on_threshold={on_threshold!r}; the band "
                        "needs off_threshold <= on_threshold (swap them)")
        for name, value in (("on_threshold", on_threshold), ("off_threshold", off_threshold),
                            ("on_value", on_value), ("off_value", off_value), ("initial_state", initial_state)):
            self.declare_dynamic_parameter(name, value)
        self.declare_input_port()
        self.declare_discrete_state(default_value=_START, dtype=jnp.int32)
        _declare_start_update(self, self._start)
        self.declare_output_port(self._output, requires_inputs=True)
        # Each guard is live only in the states it can leave; elsewhere it is held on the side that
        # cannot trigger it, so switching the state never fires the other guard by itself.
        self.declare_zero_crossing(self._on_guard, self._set(_ON), direction="negative_then_non_negative",
                                   name="switch_on")
        self.declare_zero_crossing(self._off_guard, self._set(_OFF), direction="positive_then_non_positive",
                                   name="switch_off")

    @staticmethod
    def _set(value):
        return lambda time, state, u, **p: state.with_discrete_state(value)

    @staticmethod
    def _settled(u, p):
        u = jnp.reshape(u, ())
        return jnp.where(u >= p["on_threshold"], _ON, jnp.where(u <= p["off_threshold"], _OFF, _BAND))

    def _start(self, time, state, u, **p):
        return self._settled(u, p)

    def _on_guard(self, time, state, u, **p):
        r = state.discrete_state
        return jnp.where((r == _OFF) | (r == _BAND), jnp.reshape(u, ()) - p["on_threshold"], 1.0)

    def _off_guard(self, time, state, u, **p):
        r = state.discrete_state
        return jnp.where((r == _ON) | (r == _BAND), jnp.reshape(u, ()) - p["off_threshold"], -1.0)

    def _output(self, time, state, u, **p):
        r = jnp.where(state.discrete_state == _START, self._settled(u, p), state.discrete_state)
        return jnp.where(r == _ON, p["on_value"], jnp.where(r == _OFF, p["off_value"], p["initial_state"]))


_CRITERIA = (">=", ">", "<=", "<", "==", "!=")
_SWITCH_MODES = ("where", "soft")


@block_info(
    category="logic",
    summary="Passes data_a when control meets the criterion against threshold, else data_b.",
    description=(
        "y = data_a if criteria(control, threshold) else data_b, with criteria one of '>=', '>', '<=', '<', "
        "'==', '!='. mode='where' is a hard switch whose level control = threshold is a zero crossing (the "
        "solver stops at the switch). mode='soft' blends smoothly, y = w*data_a + (1-w)*data_b with "
        "w = sigmoid(sharpness*(control - threshold)) for '>'/'>=' (mirrored for '<'/'<='), "
        "w = exp(-(sharpness*(control - threshold))**2) for '==' and 1 minus that for '!='."
    ),
    parameters={
        "threshold": "Level control is compared with (dynamic).",
        "criteria": ParamDoc("The comparison.", choices=_CRITERIA),
        "mode": ParamDoc("Hard ('where') or smooth ('soft') switching.", choices=_SWITCH_MODES),
        "sharpness": ParamDoc("Steepness of the soft blend (dynamic, > 0).", unit="1/control"),
    },
    inputs=[PortDoc("data_a", "Passed when the criterion holds."), PortDoc("control", "Compared with threshold."),
            PortDoc("data_b", "Passed otherwise.")],
    outputs=[PortDoc("out_0", "data_a or data_b (or their blend).")],
    differentiable=True,
    example="Switch(threshold=0.5, criteria='>')",
)
class Switch(LeafSystem):
    def __init__(self, threshold=0.0, criteria=">=", mode="where", sharpness=10.0, **kwargs):
        super().__init__(**kwargs)
        self.criteria = _choice(self, "criteria", criteria, _CRITERIA)
        self._mode = _choice(self, "mode", mode, _SWITCH_MODES)
        if np.ndim(resolve(sharpness)) == 0 and not float(resolve(sharpness)) > 0:
            _fail(self, f"sharpness={sharpness!r} must be positive")
        self.declare_dynamic_parameter("threshold", threshold)
        self.declare_dynamic_parameter("sharpness", sharpness)
        self.declare_static_parameters(criteria=self.criteria, mode=self._mode)
        self.declare_input_port("data_a")
        self.declare_input_port("control")
        self.declare_input_port("data_b")
        self.declare_output_port(self._output, requires_inputs=True)
        if self._mode == "where":
            self.declare_discrete_state(default_value=lambda a, c, b: _Latch(
                jnp.asarray(False), jnp.zeros(jnp.shape(c), dtype=bool)))
            _declare_start_update(self, lambda time, state, a, c, b, **p: _latch_at_start(
                self._level(c, p), self._holds(c, p["threshold"])))
            self.declare_zero_crossing(lambda time, state, a, c, b, **p: _level_guard(self._level(c, p)),
                                       self._reset, direction="crosses_zero", name="switch")

    @staticmethod
    def _level(c, p):
        c = jnp.asarray(c)
        return jnp.broadcast_to(c - p["threshold"], jnp.shape(c))

    def _holds(self, c, threshold):
        c = jnp.asarray(c)
        if self.criteria in _COMPARE:
            return jnp.broadcast_to(_COMPARE[self.criteria](c, threshold), jnp.shape(c))
        same = jnp.broadcast_to(c == threshold, jnp.shape(c))
        return same if self.criteria == "==" else ~same

    def _reset(self, time, state, a, c, b, **p):
        latch = _latch_at_event(state.discrete_state, self._level(c, p), self._holds(c, p["threshold"]))
        return state.with_discrete_state(latch)

    def _output(self, time, state, a, c, b, **p):
        if self._mode == "where":
            return jnp.where(_branch(state.discrete_state, self._holds(c, p["threshold"])), a, b)
        d = p["sharpness"] * (c - p["threshold"])
        if self.criteria in (">", ">="):
            w = jax.nn.sigmoid(d)
        elif self.criteria in ("<", "<="):
            w = jax.nn.sigmoid(-d)
        else:
            w = jnp.exp(-d * d)
            w = w if self.criteria == "==" else 1.0 - w
        return w * a + (1.0 - w) * b


@block_info(
    category="logic",
    summary="Selects one of n data inputs by an index input.",
    description=(
        "Input 0 is the selector: rounded to the nearest integer and clipped to [0, n_data_inputs - 1], it picks "
        "data input 1 + index. A change of the selected index is an event. Data inputs must broadcast to one "
        "shape."
    ),
    parameters={
        "n_data_inputs": ParamDoc("Number of data inputs.", type="int"),
        "choice_names": ParamDoc("Optional names of the data input ports (default in_1 .. in_n).", type="list"),
    },
    inputs=[PortDoc("in_0", "Selector (index of the data input).", shape="scalar"),
            PortDoc("in_{i}", "Data input i (i = 1 .. n_data_inputs), or the port named choice_names[i-1].")],
    outputs=[PortDoc("out_0", "The selected data input.")],
    differentiable=True,
    example="MultiPortSwitch(3)",
    example_args={"n_data_inputs": 2},
)
class MultiPortSwitch(LeafSystem):
    def __init__(self, n_data_inputs, choice_names=None, **kwargs):
        super().__init__(**kwargs)
        n = resolve(n_data_inputs)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            _fail(self, f"n_data_inputs={n_data_inputs!r} must be an integer >= 1")
        self.n = int(n)
        names = [f"in_{i + 1}" for i in range(self.n)]
        if choice_names is not None:
            names = [str(c) for c in choice_names]
            if len(names) != self.n:
                _fail(self, f"choice_names has {len(names)} name(s) but n_data_inputs={self.n}; give one per input")
            if len(set(names)) != len(names) or "in_0" in names:
                _fail(self, f"choice_names={list(choice_names)!r} must be distinct and must not be 'in_0' "
                            "(the selector)")
        self.declare_static_parameters(n_data_inputs=self.n, choice_names=None if choice_names is None else names)
        self.declare_input_port()
        for name in names:
            self.declare_input_port(name)
        self.declare_discrete_state(default_value=_Latch(False, 0), dtype=None)
        self._index_latch = lambda time, state, sel, *data, **p: state.with_discrete_state(
            _Latch(True, self._index(sel)))
        _declare_start_update(self, lambda time, state, sel, *data, **p: _Latch(True, self._index(sel)))
        self.declare_output_port(self._output, requires_inputs=True)
        self.declare_zero_crossing(lambda time, state, sel, *data, **p: self._index(sel).astype(jnp.float64),
                                   self._index_latch, direction="edge_detection", name="selection")

    def _index(self, sel):
        return jnp.clip(jnp.round(jnp.reshape(jnp.asarray(sel), ())), 0, self.n - 1).astype(jnp.int64)

    def _output(self, time, state, sel, *data, **p):
        index = _branch(state.discrete_state, self._index(sel))
        return jnp.stack(jnp.broadcast_arrays(*data))[index]


@block_info(
    category="logic",
    summary="y = true_value if pred else false_value, element-wise.",
    description="A change of the predicate is an event, so the solver stops where the output jumps.",
    inputs=[PortDoc("in_0", "Predicate (taken as boolean)."), PortDoc("in_1", "Value when true."),
            PortDoc("in_2", "Value when false.")],
    outputs=[PortDoc("out_0", "where(pred, true_value, false_value).")],
    differentiable=True,
)
class IfThenElse(LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for _ in range(3):
            self.declare_input_port()
        self.declare_discrete_state(default_value=lambda pred, a, b: _Latch(
            jnp.asarray(False), jnp.zeros(jnp.shape(pred), dtype=bool)))
        def latch(time, state, pred, a, b, **p):
            return _Latch(jnp.asarray(True), jnp.asarray(pred).astype(bool))

        _declare_start_update(self, latch)
        self.declare_output_port(self._output, requires_inputs=True)
        self.declare_zero_crossing(
            lambda time, state, pred, a, b, **p: _change_guard(jnp.asarray(pred).astype(bool)),
            lambda time, state, *u, **p: state.with_discrete_state(latch(time, state, *u, **p)),
            direction="edge_detection", name="predicate")

    @staticmethod
    def _output(time, state, pred, a, b, **p):
        return jnp.where(_branch(state.discrete_state, jnp.asarray(pred).astype(bool)), a, b)


def _row(block: LeafSystem, row, n_inputs: int, index: int):
    if isinstance(row, dict):
        if set(row) != {"inputs", "output"}:
            _fail(block, f"rows[{index}]={row!r} must have the keys 'inputs' and 'output'")
        pattern, output = row["inputs"], row["output"]
    else:
        try:
            pattern, output = row
        except (TypeError, ValueError):
            _fail(block, f"rows[{index}]={row!r} must be a pair (inputs, output)")
    pattern = list(pattern) if isinstance(pattern, (list, tuple, np.ndarray)) else [pattern]
    if len(pattern) != n_inputs:
        _fail(block, f"rows[{index}] has {len(pattern)} input value(s) but n_inputs={n_inputs}")
    for v in pattern:
        if v is not None and v not in (0, 1, True, False):
            _fail(block, f"rows[{index}] input value {v!r} must be True, False (1, 0) or None (any)")
    return [None if v is None else bool(v) for v in pattern], output


@block_info(
    category="logic",
    summary="A truth table: the output of the first row whose pattern matches the boolean inputs.",
    description=(
        "rows is a list of (inputs, output) pairs (or {'inputs': ..., 'output': ...} dicts); inputs has one "
        "entry per input port, True, False or None (matches either). The output is that of the first matching "
        "row, or default_output when none matches. Outputs are dynamic parameters ('outputs', stacked in row "
        "order, and 'default_output') and must share one shape."
    ),
    parameters={
        "rows": ParamDoc("List of (input pattern, output) rows.", type="list"),
        "n_inputs": ParamDoc("Number of boolean inputs.", type="int"),
        "default_output": "Output when no row matches.",
        "input_names": ParamDoc("Optional names of the input ports (default in_0 ..).", type="list"),
    },
    inputs=[PortDoc("in_{i}", "Boolean input i (non-zero is true).")],
    outputs=[PortDoc("out_0", "The matching row's output.")],
    differentiable=False,
    example="TruthTable([((True, True), 1.0), ((True, None), 2.0)], n_inputs=2, default_output=0.0)",
    example_args={"rows": [((True,), 1.0)], "n_inputs": 1, "default_output": 0.0},
)
class TruthTable(LeafSystem):
    def __init__(self, rows, n_inputs, default_output, input_names=None, **kwargs):
        super().__init__(**kwargs)
        n = resolve(n_inputs)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            _fail(self, f"n_inputs={n_inputs!r} must be an integer >= 1")
        n = int(n)
        parsed = [_row(self, r, n, i) for i, r in enumerate(rows)]
        names = None
        if input_names is not None:
            names = [str(s) for s in input_names]
            if len(names) != n or len(set(names)) != n:
                _fail(self, f"input_names={list(input_names)!r} must be {n} distinct names")
        default = jnp.asarray(resolve(default_output), dtype=jnp.float64)
        try:
            outputs = jnp.stack([jnp.broadcast_to(jnp.asarray(o, dtype=jnp.float64), default.shape)
                                 for _, o in parsed]) if parsed else jnp.zeros((0,) + default.shape)
        except (TypeError, ValueError):
            _fail(self, f"row outputs must all have the shape of default_output {default.shape}")
        self.patterns = [p for p, _ in parsed]
        self.declare_static_parameters(n_inputs=n, input_names=names,
                                       patterns=[[(-1 if v is None else int(v)) for v in p] for p in self.patterns])
        self.declare_dynamic_parameter("outputs", outputs)
        self.declare_dynamic_parameter("default_output", default)
        for i in range(n):
            self.declare_input_port(None if names is None else names[i])
        self.declare_output_port(self._output, requires_inputs=True)

    def _output(self, time, state, *inputs, **p):
        bits = [jnp.reshape(jnp.asarray(u), ()).astype(bool) for u in inputs]
        y = p["default_output"]
        for r in reversed(range(len(self.patterns))):  # the first matching row wins
            match = jnp.asarray(True)
            for bit, want in zip(bits, self.patterns[r]):
                if want is not None:
                    match = match & (bit == want)
            y = jnp.where(match, p["outputs"][r], y)
        return y


class TruthTableBuilder:
    """Builds a `TruthTable` row by row.

    ```python
    table = (TruthTableBuilder(n_inputs=2).add_row((True, False), 1.0)
             .add_row((None, True), 2.0).default(0.0).build(name="tt"))
    ```
    """

    def __init__(self, n_inputs: int, input_names: Sequence[str] | None = None):
        self.n_inputs = n_inputs
        self.input_names = input_names
        self.rows: list[tuple] = []
        self.default_output: Any = 0.0

    def add_row(self, inputs: Sequence[bool | None], output: Any) -> "TruthTableBuilder":
        self.rows.append((tuple(inputs), output))
        return self

    def default(self, output: Any) -> "TruthTableBuilder":
        self.default_output = output
        return self

    def build(self, **kwargs: Any) -> TruthTable:
        return TruthTable(self.rows, self.n_inputs, self.default_output, input_names=self.input_names, **kwargs)


class _EdgeState(NamedTuple):
    started: Any  # whether a sample has been taken (deferred defaults are zeros, so False)
    previous: Any  # the input at the latest sample (bool)
    output: Any  # whether that sample was an edge


_EDGES = ("rising", "falling", "either")


@block_info(
    category="logic",
    summary="Detects rising, falling or either edges of a boolean input, sampled every dt.",
    description=(
        "At each sample t_k = t0 + k*dt the input (non-zero is true) is compared with the previous sample "
        "(initial_state before the first); the output is true over [t_k, t_k + dt) when an edge of the chosen "
        "kind occurred at t_k. The output is held (no direct feedthrough)."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "edge_detection": ParamDoc("Which edges to detect.", choices=_EDGES),
        "initial_state": "The input value assumed before the first sample (bool).",
    },
    inputs=[PortDoc("in_0", "Signal, taken as boolean.")],
    outputs=[PortDoc("out_0", "True at an edge (bool), held for one sample.")],
    differentiable=False,
    example="EdgeDetection(0.1, 'rising')",
    example_args={"dt": 0.1, "edge_detection": "rising"},
)
class EdgeDetection(LeafSystem):
    def __init__(self, dt, edge_detection, initial_state=False, **kwargs):
        super().__init__(**kwargs)
        try:
            period = float(resolve(dt))
        except (TypeError, ValueError):
            period = float("nan")
        if not (period > 0 and np.isfinite(period)):
            _fail(self, f"dt={dt!r} must be positive and finite")
        self.edge = _choice(self, "edge_detection", edge_detection, _EDGES)
        self.initial = bool(resolve(initial_state))
        self.declare_static_parameters(dt=period, edge_detection=self.edge, initial_state=self.initial)
        self.declare_input_port()
        self.declare_discrete_state(default_value=lambda u: _EdgeState(
            jnp.asarray(False), jnp.zeros(jnp.shape(u), dtype=bool), jnp.zeros(jnp.shape(u), dtype=bool)))
        self.declare_periodic_update(self._update, period=period, offset=0.0)
        self.declare_output_port(lambda time, state, *u, **p: state.discrete_state.output, requires_inputs=False)

    def _update(self, time, state, u, **p):
        started, previous, _ = state.discrete_state
        previous = jnp.where(started, previous, self.initial)
        current = jnp.asarray(u).astype(bool)
        rising, falling = current & ~previous, previous & ~current
        edge = {"rising": rising, "falling": falling, "either": rising | falling}[self.edge]
        return _EdgeState(jnp.asarray(True), current, edge)
