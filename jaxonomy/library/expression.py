"""Blocks whose equations are strings: `ExpressionODE` and `Expression`.

The strings are parsed by a whitelist parser built on Python's `ast` module:
only arithmetic, comparisons, `a if c else b`, boolean operators, calls of
the math functions in `FUNCTIONS`, numeric literals, subscripts by a literal
integer, and the names the block declares (states, inputs, parameters, `t`,
`pi`, `e`) are accepted. Nothing is ever passed to `eval` or `exec`: the
syntax tree is turned into a tree of small closures over `jax.numpy`.

```python
ode = ExpressionODE(states=["x", "v"], equations=["v", "-k*x - c*v + u"],
                    parameters={"k": 2.0, "c": 0.5}, inputs=["u"], initial_state=[1.0, 0.0])
f = parse_expression("a*sin(u)", names={"a", "u"})
f({"a": 2.0, "u": 0.5})  # 2*sin(0.5)
```
"""

from __future__ import annotations

import ast
import difflib
import math
import operator
from typing import Any, Callable, Iterable, Mapping, Sequence

import jax.numpy as jnp

from ..framework.errors import ParameterError, ShapeError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info

__all__ = ["ExpressionODE", "Expression", "ExpressionError", "parse_expression", "check_formula_text", "FUNCTIONS",
           "RESERVED_NAMES"]

MAX_EXPRESSION_LENGTH = 2000
MAX_NODES = 400
MAX_EXPONENT = 1000.0
MAX_LITERAL = 1e300


class ExpressionError(ParameterError):
    """An expression string is not allowed or does not parse."""


def _nary(fn: Callable) -> Callable:
    def reduce(*args):
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
        return out

    return reduce


# name -> (function, number of arguments; None for 2 or more)
FUNCTIONS: dict[str, tuple[Callable, int | None]] = {
    "sin": (jnp.sin, 1), "cos": (jnp.cos, 1), "tan": (jnp.tan, 1),
    "asin": (jnp.arcsin, 1), "acos": (jnp.arccos, 1), "atan": (jnp.arctan, 1),
    "arcsin": (jnp.arcsin, 1), "arccos": (jnp.arccos, 1), "arctan": (jnp.arctan, 1),
    "atan2": (jnp.arctan2, 2), "arctan2": (jnp.arctan2, 2),
    "sinh": (jnp.sinh, 1), "cosh": (jnp.cosh, 1), "tanh": (jnp.tanh, 1),
    "exp": (jnp.exp, 1), "log": (jnp.log, 1), "log10": (jnp.log10, 1), "log2": (jnp.log2, 1),
    "sqrt": (jnp.sqrt, 1), "abs": (jnp.abs, 1), "sign": (jnp.sign, 1),
    "floor": (jnp.floor, 1), "ceil": (jnp.ceil, 1), "hypot": (jnp.hypot, 2),
    "min": (_nary(jnp.minimum), None), "max": (_nary(jnp.maximum), None),
    "clip": (jnp.clip, 3), "where": (jnp.where, 3), "pow": (jnp.power, 2),
}
CONSTANTS = {"pi": math.pi, "e": math.e}
RESERVED_NAMES = frozenset(FUNCTIONS) | frozenset(CONSTANTS) | {"t"}

_BINARY = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
    ast.Pow: jnp.power, ast.Mod: jnp.mod, ast.FloorDiv: jnp.floor_divide,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg, ast.Not: jnp.logical_not}
_COMPARE = {
    ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge,
    ast.Eq: jnp.equal, ast.NotEq: jnp.not_equal,
}
_SYMBOLS = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.Mod: "%", ast.FloorDiv: "//",
}

Env = Mapping[str, Any]


def _short(text: str, limit: int = 80) -> str:
    return repr(text) if len(text) <= limit else repr(text[:limit]) + "..."
Compiled = Callable[[Env], Any]


def _allowed_summary() -> str:
    return ("allowed: numbers, the declared names, + - * / ** % //, comparisons, 'and'/'or'/'not', "
            "'a if cond else b', x[i], and the functions " + ", ".join(sorted(FUNCTIONS)))


class _Compiler:
    """Walks an `ast` tree, accepting only whitelisted nodes, into closures."""

    def __init__(self, text: str, names: Iterable[str], where: str):
        self.text = text
        self.names = set(names) | {"t"}
        self.where = where
        self.count = 0

    def fail(self, what: str) -> ExpressionError:
        return ExpressionError(f"{self.where}: {what} in expression {_short(self.text)}; {_allowed_summary()}")

    def compile(self, node: ast.AST) -> Compiled:
        self.count += 1
        if self.count > MAX_NODES:
            raise ExpressionError(
                f"{self.where}: expression {_short(self.text)} has more than {MAX_NODES} parts; "
                "split it into several blocks"
            )
        method = getattr(self, f"_{type(node).__name__}", None)
        if method is None:
            raise self.fail(_describe_forbidden(node))
        return method(node)

    # -- leaves -------------------------------------------------------------
    def _Constant(self, node: ast.Constant) -> Compiled:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"the literal {value!r} is not a number")
        # Compare before converting: float() of a 400-digit integer raises OverflowError.
        if abs(value) > MAX_LITERAL or not math.isfinite(value):
            raise ExpressionError(f"{self.where}: the number {_literal_text(self.text, node, value)} in expression "
                                  f"{_short(self.text)} is too large; numbers must be at most {MAX_LITERAL:g} in "
                                  "magnitude")
        v = float(value)
        return lambda env: v

    def _Name(self, node: ast.Name) -> Compiled:
        name = node.id
        if name in CONSTANTS:
            v = CONSTANTS[name]
            return lambda env: v
        if name in FUNCTIONS:
            raise self.fail(f"'{name}' is a function; call it as {name}(...)")
        if name not in self.names:
            close = difflib.get_close_matches(name, sorted(self.names), n=3)
            hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
            known = ", ".join(sorted(self.names))
            raise ExpressionError(
                f"{self.where}: unknown name '{name}'{hint} in expression {_short(self.text)}; "
                f"declare it as a state, input or parameter. Known names: {known}"
            )
        return lambda env: env[name]

    # -- operators ------------------------------------------------------------
    def _BinOp(self, node: ast.BinOp) -> Compiled:
        op = _BINARY.get(type(node.op))
        if op is None:
            raise self.fail(f"the operator {type(node.op).__name__} is not allowed")
        if isinstance(node.op, ast.Pow):
            self._check_exponent(node)
        elif isinstance(node.op, ast.Mult) and _constant_value(node) is _OVERFLOW:
            raise ExpressionError(f"{self.where}: the product {_segment(self.text, node)} in expression "
                                  f"{_short(self.text)} overflows (its value is above 1.8e308); use smaller numbers")
        left, right = self.compile(node.left), self.compile(node.right)
        return lambda env: op(left(env), right(env))

    def _check_exponent(self, node: ast.BinOp) -> None:
        exponent = _constant_value(node.right)
        if exponent is _OVERFLOW:
            raise self.fail("an exponent is too large (it overflows)")
        if exponent is not None and abs(exponent) > MAX_EXPONENT:
            raise self.fail(f"the exponent {exponent:g} is too large (at most {MAX_EXPONENT:g} in magnitude)")
        base = _constant_value(node.left)
        if base is _OVERFLOW or _constant_value(node) is _OVERFLOW:
            raise ExpressionError(f"{self.where}: the power {_segment(self.text, node)} in expression "
                                  f"{_short(self.text)} overflows (its value is above 1.8e308); use a smaller "
                                  "exponent or base")

    def _UnaryOp(self, node: ast.UnaryOp) -> Compiled:
        op = _UNARY.get(type(node.op))
        if op is None:
            raise self.fail(f"the operator {type(node.op).__name__} is not allowed")
        operand = self.compile(node.operand)
        return lambda env: op(operand(env))

    def _Compare(self, node: ast.Compare) -> Compiled:
        ops = []
        for op in node.ops:
            fn = _COMPARE.get(type(op))
            if fn is None:
                raise self.fail(f"the comparison {type(op).__name__} is not allowed")
            ops.append(fn)
        parts = [self.compile(node.left)] + [self.compile(c) for c in node.comparators]

        def run(env):
            values = [p(env) for p in parts]
            out = ops[0](values[0], values[1])
            for k in range(1, len(ops)):
                out = jnp.logical_and(out, ops[k](values[k], values[k + 1]))
            return out

        return run

    def _BoolOp(self, node: ast.BoolOp) -> Compiled:
        fn = jnp.logical_and if isinstance(node.op, ast.And) else jnp.logical_or
        parts = [self.compile(v) for v in node.values]
        return lambda env: _nary(fn)(*[p(env) for p in parts])

    def _IfExp(self, node: ast.IfExp) -> Compiled:
        test, body, orelse = self.compile(node.test), self.compile(node.body), self.compile(node.orelse)
        return lambda env: jnp.where(test(env), body(env), orelse(env))

    def _Call(self, node: ast.Call) -> Compiled:
        if not isinstance(node.func, ast.Name):
            raise self.fail("calling anything but a listed function by its name is not allowed (no attribute "
                            "access, no calls of call results)")
        name = node.func.id
        if name not in FUNCTIONS:
            close = difflib.get_close_matches(name, sorted(FUNCTIONS), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise self.fail(f"the function '{name}' is not allowed{hint}")
        if node.keywords:
            raise self.fail(f"keyword arguments to {name}() are not allowed")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise self.fail(f"*args in {name}() are not allowed")
        fn, arity = FUNCTIONS[name]
        n = len(node.args)
        if (arity is None and n < 2) or (arity is not None and n != arity):
            want = "at least 2" if arity is None else str(arity)
            raise self.fail(f"{name}() takes {want} argument(s), got {n}")
        args = [self.compile(a) for a in node.args]
        return lambda env: fn(*[a(env) for a in args])

    def _Subscript(self, node: ast.Subscript) -> Compiled:
        index = node.slice
        value = _constant_value(index)
        if value is None or value is _OVERFLOW or float(value) != int(value):
            raise self.fail("an index must be a literal integer, as in x[0]")
        if not isinstance(node.value, ast.Name):
            raise self.fail("only a declared name can be indexed, as in x[0]")
        base = self.compile(node.value)
        k = int(value)
        return lambda env: jnp.asarray(base(env))[k]


_OVERFLOW = object()


def _segment(text: str, node: ast.AST, limit: int = 40) -> str:
    part = ast.get_source_segment(text.strip(), node) or ""
    return repr(part) if len(part) <= limit else repr(part[:limit]) + "..."


def _literal_text(text: str, node: ast.AST, value: Any) -> str:
    """The literal as written, shortened: '1000...0 (401 digits)' rather than all of it."""
    part = ast.get_source_segment(text.strip(), node) or repr(value)
    return part if len(part) <= 24 else f"{part[:12]}...{part[-4:]} ({len(part)} characters)"


def check_formula_text(text: str, where: str) -> None:
    """Refuse characters a formula cannot mean: formulas are ASCII.

    Python's parser folds identifiers to NFKC, so a full-width 'ｘ' would silently become the state
    'x'; a lone surrogate cannot be parsed at all; a NUL byte ends the source."""
    for position, char in enumerate(text):
        if char.isascii() and (char.isprintable() or char in "\t\n\r"):
            continue
        code = ord(char)
        if 0xD800 <= code <= 0xDFFF:
            what = f"a lone surrogate (U+{code:04X})"
        elif char.isascii():
            what = f"the control character U+{code:04X}"
        else:
            what = f"the non-ASCII character {char!r} (U+{code:04X})"
        raise ExpressionError(f"{where}: {what} at position {position} of expression {ascii(_shorten(text))}; "
                              "formulas are written in ASCII (letters a-z, A-Z, digits, '_', operators); "
                              "rename non-ASCII names, e.g. 'θ' to 'theta'")


def _shorten(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


def _constant_value(node: ast.AST) -> Any:
    """The float value of a subtree made only of literals and arithmetic, else None.

    Computed with Python floats, which overflow (never hang) on huge powers.
    """
    try:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value,
                                                                                                     bool):
            return float(node.value)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            inner = _constant_value(node.operand)
            if inner is None or inner is _OVERFLOW:
                return inner
            return -inner if isinstance(node.op, ast.USub) else inner
        if isinstance(node, ast.BinOp) and type(node.op) in (ast.Add, ast.Sub, ast.Mult, ast.Pow):
            a, b = _constant_value(node.left), _constant_value(node.right)
            if a is _OVERFLOW or b is _OVERFLOW:
                return _OVERFLOW
            if a is None or b is None:
                return None
            if isinstance(node.op, ast.Pow):
                if abs(b) > MAX_EXPONENT:
                    return _OVERFLOW
                value = math.pow(a, b)
            else:
                value = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul}[type(node.op)](a, b)
            return value if math.isfinite(value) else _OVERFLOW
    except (OverflowError, ValueError, ZeroDivisionError):
        return _OVERFLOW
    return None


def _describe_forbidden(node: ast.AST) -> str:
    if isinstance(node, ast.Attribute):
        return f"attribute access ('.{node.attr}') is not allowed"
    if isinstance(node, (ast.Lambda, ast.FunctionDef)):
        return "lambdas and function definitions are not allowed"
    if isinstance(node, (ast.ListComp, ast.GeneratorExp, ast.SetComp, ast.DictComp)):
        return "comprehensions are not allowed"
    if isinstance(node, (ast.List, ast.Tuple, ast.Set, ast.Dict)):
        return "lists, tuples and dicts are not allowed (write one expression per value)"
    if isinstance(node, ast.NamedExpr):
        return "assignments are not allowed"
    if isinstance(node, ast.JoinedStr):
        return "strings are not allowed"
    return f"{type(node).__name__} syntax is not allowed"


def parse_expression(text: str, names: Iterable[str], where: str = "expression") -> Compiled:
    """Compile `text` into a function `f(env) -> value` over `jax.numpy`.

    `names` are the variables the expression may use (besides `t`, `pi`, `e`);
    `env` maps each used name to its value. Raises `ExpressionError` naming
    what is not allowed, for anything outside the whitelist (attribute access,
    imports, unknown names or functions, exponents above 1000, ...).
    """
    if not isinstance(text, str):
        raise ExpressionError(f"{where}: expected an expression string, got {type(text).__name__} {text!r}")
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ExpressionError(f"{where}: expression is {len(text)} characters long; the limit is "
                              f"{MAX_EXPRESSION_LENGTH}. Split it into several blocks")
    if not text.strip():
        raise ExpressionError(f"{where}: the expression is empty; write a formula such as '-k*x'")
    check_formula_text(text, where)
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{where}: expression {_short(text)} does not parse: {exc.msg}; "
                              "write a single Python-style formula such as '-k*x + u'") from None
    except (RecursionError, MemoryError):
        raise ExpressionError(f"{where}: expression {_short(text)} is nested too deeply; simplify it") from None
    except ValueError as exc:  # e.g. an integer literal above Python's 4300-digit conversion limit
        raise ExpressionError(f"{where}: expression {_short(text)} does not parse: {exc}; write a single "
                              "Python-style formula such as '-k*x + u'") from None
    compiler = _Compiler(text, names, where)
    try:
        return compiler.compile(tree.body)
    except RecursionError:
        raise ExpressionError(f"{where}: expression {_short(text)} is nested too deeply; simplify it") from None


def _check_names(block: str, groups: Mapping[str, Sequence[str]]) -> None:
    seen: dict[str, str] = {}
    for kind, names in groups.items():
        for name in names:
            if not isinstance(name, str) or not name.isidentifier() or not name.isascii():
                raise ExpressionError(f"{block}: {kind} name {ascii(name)} is not a valid identifier; use ASCII "
                                      "letters, digits and '_' (not starting with a digit)")
            if name in RESERVED_NAMES:
                raise ExpressionError(f"{block}: {kind} name '{name}' is reserved (a function, a constant or "
                                      "the time 't'); choose another name")
            if name in seen:
                raise ExpressionError(f"{block}: the name '{name}' is used both as {seen[name]} and as {kind}; "
                                      "names must be unique")
            seen[name] = kind


def _string_list(block: str, what: str, value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    try:
        return [v if isinstance(v, str) else _bad(block, what, value) for v in value]
    except TypeError:
        return _bad(block, what, value)


def _bad(block: str, what: str, value: Any):
    raise ExpressionError(f"{block}: {what} must be a list of strings, got {value!r}")


def _parameter_dict(block: str, value: Any) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ExpressionError(f"{block}: parameters must be a mapping of name to number, got {value!r}")
    return dict(value)


@block_info(
    category="dynamics",
    summary="Continuous ODE whose right-hand sides are formula strings: x' = f(t, x, u, p).",
    description=(
        "One state per entry of `states`; `equations[i]` is the time derivative of `states[i]`, a formula in "
        "the state names, the input names, the parameter names, `t`, `pi` and `e`. Formulas may use "
        "+ - * / ** % //, comparisons, 'and'/'or'/'not', 'a if cond else b', x[i] and the functions "
        + ", ".join(sorted(FUNCTIONS)) + ". Parameters are dynamic (they can be fitted and swept). "
        "One input port per entry of `inputs`, named after it; one output, the state vector. "
        "Formulas are parsed by a whitelist parser, never evaluated as Python."
    ),
    parameters={
        "states": ParamDoc("State names, in order.", type="list[str]"),
        "equations": ParamDoc("One formula per state: its time derivative.", type="list[str]"),
        "parameters": ParamDoc("Mapping of parameter name to value (numbers or arrays).", type="dict"),
        "inputs": ParamDoc("Input names; each becomes an input port of that name.", type="list[str]"),
        "initial_state": ParamDoc("Initial value of each state (zeros when omitted).", type="array"),
    },
    inputs=[PortDoc("{input name}", "One port per entry of `inputs`, named after it (index i = inputs[i]).")],
    outputs=[PortDoc("out_0", "The state vector, in the order of `states`.", shape="(len(states),)")],
    example=('ExpressionODE(states=["x", "v"], equations=["v", "-k*x - c*v + u"], '
             'parameters={"k": 2.0, "c": 0.5}, inputs=["u"], initial_state=[1.0, 0.0])'),
    example_args={"states": ["x"], "equations": ["-x"]},
)
class ExpressionODE(LeafSystem):
    def __init__(self, states, equations, parameters=None, inputs=None, initial_state=None, **kwargs):
        super().__init__(**kwargs)
        label = f"ExpressionODE '{self.name}'"
        states = _string_list(label, "states", states)
        equations = _string_list(label, "equations", equations)
        inputs = _string_list(label, "inputs", inputs)
        params = _parameter_dict(label, parameters)
        if not states:
            raise ExpressionError(f"{label}: give at least one state name, e.g. states=['x']")
        if len(equations) != len(states):
            raise ExpressionError(f"{label}: {len(states)} states {states} but {len(equations)} equations; "
                                  "give one equation (the time derivative) per state")
        _check_names(label, {"state": states, "input": inputs, "parameter": list(params)})
        names = set(states) | set(inputs) | set(params)
        self._rhs = [parse_expression(eq, names, where=f"{label}, equation for {s}'")
                     for s, eq in zip(states, equations)]
        self._state_names, self._input_names = tuple(states), tuple(inputs)
        self._constructor_arguments = dict(states=list(states), equations=list(equations), parameters=params,
                                           inputs=list(inputs), initial_state=initial_state)
        self.declare_static_parameters(states=tuple(states), equations=tuple(equations), inputs=tuple(inputs))
        for name, value in params.items():
            self.declare_dynamic_parameter(name, value)
        for name in inputs:
            self.declare_input_port(name=name)
        x0 = jnp.zeros(len(states)) if initial_state is None else jnp.asarray(initial_state, dtype=jnp.float64)
        if x0.shape != (len(states),):
            raise ParameterError(f"{label}: initial_state has shape {x0.shape}; give one value per state "
                                 f"({len(states)}: {states})")
        self.declare_continuous_state(default_value=x0, ode=self._ode, requires_inputs=bool(inputs))
        self.declare_continuous_state_output()

    def _env(self, time, x, inputs, params) -> dict:
        env = dict(params)
        env["t"] = time
        env.update({name: x[k] for k, name in enumerate(self._state_names)})
        env.update(zip(self._input_names, inputs))
        return env

    def _ode(self, time, state, *inputs, **params):
        env = self._env(time, state.continuous_state, inputs, params)
        values = []
        for name, f in zip(self._state_names, self._rhs):
            v = jnp.asarray(f(env), dtype=jnp.float64)
            if v.shape != ():
                raise ShapeError(f"ExpressionODE '{self.name}': the equation for {name}' gives shape {v.shape}; "
                                 "each equation must be a scalar (index vector inputs, as in u[0])")
            values.append(v)
        return jnp.stack(values)


@block_info(
    category="math",
    summary="Feedthrough formula of the inputs: y = f(t, u, p), e.g. 'a*sin(u)'.",
    description=(
        "Computes one formula in the input names, the parameter names, `t`, `pi` and `e`, with + - * / ** % "
        "//, comparisons, 'and'/'or'/'not', 'a if cond else b', x[i] and the functions "
        + ", ".join(sorted(FUNCTIONS)) + ". Parameters are dynamic. One input port per entry of `inputs`, "
        "named after it; one output. Parsed by a whitelist parser, never evaluated as Python."
    ),
    parameters={
        "expression": ParamDoc("The formula, e.g. 'a*sin(u)'.", type="str"),
        "inputs": ParamDoc("Input names; each becomes an input port of that name.", type="list[str]"),
        "parameters": ParamDoc("Mapping of parameter name to value (numbers or arrays).", type="dict"),
    },
    inputs=[PortDoc("{input name}", "One port per entry of `inputs`, named after it (index i = inputs[i]).")],
    outputs=[PortDoc("out_0", "The value of the formula.")],
    example='Expression(expression="a*sin(u)", inputs=["u"], parameters={"a": 1.0})',
    example_args={"expression": "2*u"},
)
class Expression(LeafSystem):
    def __init__(self, expression, inputs=("u",), parameters=None, **kwargs):
        super().__init__(**kwargs)
        label = f"Expression '{self.name}'"
        inputs = _string_list(label, "inputs", inputs)
        params = _parameter_dict(label, parameters)
        _check_names(label, {"input": inputs, "parameter": list(params)})
        self._f = parse_expression(expression, set(inputs) | set(params), where=label)
        self._input_names = tuple(inputs)
        self._constructor_arguments = dict(expression=expression, inputs=list(inputs), parameters=params)
        self.declare_static_parameters(expression=expression, inputs=tuple(inputs))
        for name, value in params.items():
            self.declare_dynamic_parameter(name, value)
        for name in inputs:
            self.declare_input_port(name=name)
        self.declare_output_port(self._output, requires_inputs=True if inputs else False)

    def _output(self, time, state, *inputs, **params):
        env = dict(params)
        env["t"] = time
        env.update(zip(self._input_names, inputs))
        return jnp.asarray(self._f(env), dtype=jnp.float64)
