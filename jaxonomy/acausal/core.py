"""The symbolic environment and the component base class.

A component declares its variables, parameters, ports and equations as sympy
objects. Every symbol is named `f"{component.name}_{symbol}"`, so that the
compiled block's parameters are `r1_R`, `c1_C`, ... A time derivative is its
own symbol, `der_<name>`, kept in the `EqnEnv` (`ev.der(x)`), which is how the
compiler tells differential variables from algebraic ones without sympy's
`Function(t)` machinery (an order of magnitude slower on large circuits).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import numpy as np
import sympy as sp

from .errors import AcausalModelError

__all__ = ["EqnEnv", "Component", "Port", "Variable"]

_COUNTER = itertools.count()


class EqnEnv:
    """The symbolic environment shared by the components of one model: the time symbol
    `t`, the constants `e`, `pi` and `euler_gamma`, and the derivative of each variable."""

    def __init__(self) -> None:
        self.t = sp.Symbol("t", real=True)
        self.e = sp.E
        self.pi = sp.pi
        self.euler_gamma = sp.EulerGamma
        self._der: dict[sp.Symbol, sp.Symbol] = {}
        self._base: dict[sp.Symbol, sp.Symbol] = {}

    def der(self, x: sp.Symbol) -> sp.Symbol:
        """The symbol of dx/dt (created on first use)."""
        d = self._der.get(x)
        if d is None:
            d = sp.Symbol(f"der_{x.name}", real=True)
            self._der[x] = d
            self._base[d] = x
        return d

    def has_der(self, x: sp.Symbol) -> bool:
        return x in self._der

    def base(self, d: sp.Symbol) -> sp.Symbol | None:
        """The variable that `d` is the derivative of, or None."""
        return self._base.get(d)


@dataclasses.dataclass
class Variable:
    symbol: sp.Symbol
    component: "Component"
    local: str
    ic: float | None = None
    ic_fixed: bool = False


@dataclasses.dataclass
class Port:
    name: str
    domain: str
    potential: sp.Symbol
    flow: sp.Symbol
    component: "Component"
    #: Further (potential, flow) pairs of the same port, e.g. the fluid domain's (T, H):
    #: connected ports share each potential and each pair's flows sum to zero.
    extra: tuple = ()


@dataclasses.dataclass
class Parameter:
    symbol: sp.Symbol
    name: str
    value: Any
    local: str


@dataclasses.dataclass
class CausalInput:
    port_name: str
    symbol: sp.Symbol
    default: float


@dataclasses.dataclass
class CausalOutput:
    port_name: str
    expr: sp.Expr


class Component:
    """Base class of acausal components: `Component(ev, name=None)`."""

    #: A component that fixes the potential of its domain (Ground, FixedAngle, ...).
    is_reference = False
    #: An ideal voltage source (two in parallel are an error found before matching).
    is_voltage_source = False

    def __init__(self, ev: EqnEnv, name: str | None = None) -> None:
        if not isinstance(ev, EqnEnv):
            raise TypeError(f"{type(self).__name__}: the first argument must be the EqnEnv, got {type(ev).__name__}")
        self.ev = ev
        self.name = name if name is not None else f"{type(self).__name__.lower()}{next(_COUNTER)}"
        if not self.name.isidentifier():
            raise AcausalModelError(
                f"{type(self).__name__} '{self.name}': a component name must be a Python identifier "
                "(letters, digits, '_'), since it prefixes its parameters' names"
            )
        self.ports: dict[str, Port] = {}
        self.variables: dict[str, Variable] = {}
        self.parameters: dict[str, Parameter] = {}
        self.equations: list[sp.Expr] = []
        self.inputs: list[CausalInput] = []
        self.outputs: list[CausalOutput] = []
        # Ports that share a circuit for the ground check; None: all ports in one group.
        self.port_groups: list[tuple[str, ...]] | None = None

    def __repr__(self) -> str:
        return f"{type(self).__name__}('{self.name}')"

    # -- declarations used by subclasses -------------------------------------------
    def declare_variable(self, local: str, ic: Any = None, ic_fixed: bool = False) -> sp.Symbol:
        sym = sp.Symbol(f"{self.name}_{local}", real=True)
        ic_value = None if ic is None else self._scalar(f"initial value of {local}", ic)
        self.variables[local] = Variable(sym, self, local, ic_value, bool(ic_fixed))
        return sym

    def declare_parameter(self, local: str, value: Any, positive: bool = False, nonnegative: bool = False,
                          shape: tuple | None = ()) -> sp.Symbol:
        """A dynamic parameter named `f"{name}_{local}"`; `shape=()` requires a scalar."""
        if shape == ():
            value = self._scalar(local, value)
            if positive and not value > 0:
                raise AcausalModelError(
                    f"{type(self).__name__} '{self.name}': parameter {local}={value!r} must be positive"
                )
            if nonnegative and not value >= 0:
                raise AcausalModelError(
                    f"{type(self).__name__} '{self.name}': parameter {local}={value!r} must not be negative"
                )
        sym = sp.Symbol(f"{self.name}_{local}", real=True)
        self.parameters[local] = Parameter(sym, f"{self.name}_{local}", value, local)
        return sym

    def _scalar(self, what: str, value: Any) -> float:
        arr = np.asarray(value)
        if arr.shape != () or not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
            raise AcausalModelError(
                f"{type(self).__name__} '{self.name}': {what}={value!r} must be a real scalar (shape ())"
            )
        out = float(arr)
        if not np.isfinite(out):
            raise AcausalModelError(f"{type(self).__name__} '{self.name}': {what}={value!r} must be finite")
        return out

    def declare_port(self, name: str, domain: str, potential: str, flow: str,
                     extra: tuple[tuple[str, str], ...] = ()) -> Port:
        pot = self.declare_variable(f"{name}_{potential}")
        flw = self.declare_variable(f"{name}_{flow}")
        pairs = tuple((self.declare_variable(f"{name}_{a}"), self.declare_variable(f"{name}_{b}")) for a, b in extra)
        port = Port(name, domain, pot, flw, self, pairs)
        self.ports[name] = port
        return port

    def declare_input(self, local: str, default: float = 0.0) -> sp.Symbol:
        """A causal input port named `f"{name}_{local}"` whose value is the symbol returned."""
        sym = sp.Symbol(f"{self.name}_{local}_in", real=True)
        self.inputs.append(CausalInput(f"{self.name}_{local}", sym, float(default)))
        return sym

    def declare_output(self, local: str, expr: Any) -> None:
        """A causal output port named `f"{name}_{local}"` carrying `expr`."""
        self.outputs.append(CausalOutput(f"{self.name}_{local}", sp.sympify(expr)))

    def add_eqs(self, *eqs: Any) -> None:
        """Equations as `sp.Eq(a, b)` or as expressions equal to zero."""
        for eq in eqs:
            if isinstance(eq, sp.Equality):
                eq = eq.lhs - eq.rhs
            self.equations.append(sp.sympify(eq))

    def der(self, x: sp.Symbol) -> sp.Symbol:
        return self.ev.der(x)
