"""`AcausalCompiler`: from components and connections to a semi-explicit DAE.

Stages (each timed in `compiler.stage_times`):

1. `diagram_processing()`: connection sets give potential equalities and flow
   balances; the model checks (unconnected ports, circuits without ground,
   voltage sources in parallel); alias elimination (`a = ±b`, `a = 0`).
2. `index_reduction()`: equation/unknown count, Pantelides' algorithm
   (differentiating the equations of structurally singular subsets), dummy
   derivatives (Mattsson-Söderlind, pivoting on the Jacobian at the initial guess),
   then a matching and BLT ordering of the index-1 system. Blocks of one equation
   linear in its unknown, and small linear blocks, are solved symbolically; the
   rest stay implicit (rows of zeros in the mass matrix).
3. `generate_acausal_system()`: consistent initialisation and the `AcausalSystem`.
"""

from __future__ import annotations

import contextlib
import sys
import time as _time
from typing import Any

import numpy as np
import sympy as sp

from .core import Component, EqnEnv
from .diagram import AcausalDiagram
from .errors import AcausalCompilerError, AcausalModelError
from .structure import max_matching, pantelides, tarjan_scc

__all__ = ["AcausalCompiler", "SemiExplicitDAE"]

_MAX_SYMBOLIC_BLOCK = 8  # linear blocks up to this size are solved symbolically


@contextlib.contextmanager
def _deep_recursion(limit: int = 20000):
    # Augmenting paths are searched depth-first; a ladder of 50 sections can go deeper than 1000.
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, limit))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


class _Sign:
    """Union-find with signs: each variable is `sign * root` (root None means zero)."""

    def __init__(self) -> None:
        self.parent: dict = {}

    def find(self, v):
        path = []
        sign = 1
        while v in self.parent:
            p, s = self.parent[v]
            path.append((v, sign))
            sign *= s
            v = p
        for node, s_before in path:  # compress
            # node = s_before * x ... root relation: node = (sign / s_before) * root, with signs in {1,-1}
            self.parent[node] = (v, sign * s_before)
        return v, sign


class SemiExplicitDAE:
    """The generated system: `x` lists the state symbols (differential first, then
    algebraic), `n_ode` how many are differential, `mass_matrix` its diagonal."""

    def __init__(self, x, n_ode, source, names) -> None:
        self.x = list(x)
        self.n_ode = int(n_ode)
        self.source = source
        self.names = names

    @property
    def mass_matrix(self) -> np.ndarray:
        return np.array([1.0] * self.n_ode + [0.0] * (len(self.x) - self.n_ode))


class AcausalCompiler:
    """Compile an `AcausalDiagram` into an `AcausalSystem`:

    ```python
    compiler = AcausalCompiler(ev, ad)
    block = compiler(name="rc")
    ```
    """

    def __init__(self, eqn_env: EqnEnv, diagram: AcausalDiagram, scale: bool = False, verbose: bool = False,
                 condition_number_threshold: float = 1e4) -> None:
        if not isinstance(eqn_env, EqnEnv):
            raise TypeError("AcausalCompiler: the first argument must be the EqnEnv the components were built with")
        if not isinstance(diagram, AcausalDiagram):
            raise TypeError("AcausalCompiler: the second argument must be an AcausalDiagram")
        if scale:
            raise AcausalCompilerError("AcausalCompiler: scale=True is not supported; leave it False")
        self.ev = eqn_env
        self.diagram = diagram
        self.verbose = bool(verbose)
        self.condition_number_threshold = float(condition_number_threshold)
        self.stage_times: dict[str, float] = {}
        self._processed = False
        self._reduced = False
        self.sed: SemiExplicitDAE | None = None

    # ------------------------------------------------------------------ helpers
    def __call__(self, name: str = "acausal_system", leaf_backend: str = "jax", return_sed: bool = False):
        if leaf_backend != "jax":
            raise AcausalCompilerError(f"AcausalCompiler: leaf_backend={leaf_backend!r} is not supported; use 'jax'")
        self.diagram_processing()
        self.index_reduction()
        system = self.generate_acausal_system(name=name)
        return (system, self.sed) if return_sed else system

    def _timed(self, stage: str, start: float) -> None:
        self.stage_times[stage] = self.stage_times.get(stage, 0.0) + _time.perf_counter() - start
        if self.verbose:
            print(f"[acausal {self.diagram.name}] {stage}: {self.stage_times[stage] * 1e3:.1f} ms"
                  + self._stage_summary(stage), file=sys.stderr)

    def _stage_summary(self, stage: str) -> str:
        if stage == "diagram_processing":
            return (f" ({len(self.diagram.comps)} components, {len(self.connection_sets)} connection sets, "
                    f"{len(self.eqs)} equations after alias elimination)")
        if stage == "pantelides":
            return f" ({self.n_differentiated} equations differentiated)"
        if stage == "dummy_derivatives":
            return f" (dummy derivatives: {sorted(d.name for d in self.dummy_derivatives) or 'none'})"
        if stage == "blt":
            return (f" ({len(self.blocks)} blocks, {len(self.explicit)} solved explicitly, "
                    f"{len(self.implicit_vars)} algebraic rows, {len(self.states)} states)")
        return ""

    def _origin_of(self, sym) -> str:
        var = self.var_info.get(sym)
        if var is not None:
            return f"{type(var.component).__name__} '{var.component.name}' ({var.local})"
        base = self.ev.base(sym)
        if base is not None:
            return f"the derivative of {self._origin_of(base)}"
        return sym.name

    # ---------------------------------------------------------- stage 1
    def diagram_processing(self) -> None:
        if self._processed:
            return
        start = _time.perf_counter()
        comps = self.diagram.comps
        if not comps:
            raise AcausalModelError(f"AcausalDiagram '{self.diagram.name}' has no components")
        self.var_info = {}
        self.param_info = {}
        self.input_info = {}
        for c in comps:
            for v in c.variables.values():
                self.var_info[v.symbol] = v
            for p in c.parameters.values():
                self.param_info[p.symbol] = p
            for u in c.inputs:
                self.input_info[u.symbol] = u
        # Connection sets by union-find over (component, port).
        parent: dict = {}

        def find(k):
            while parent.get(k, k) != k:
                parent[k] = parent.get(parent[k], parent[k])
                k = parent[k]
            return k

        connected = set()
        for ca, pa, cb, pb in self.diagram.connections:
            ka, kb = (ca.name, pa), (cb.name, pb)
            connected.update((ka, kb))
            ra, rb = find(ka), find(kb)
            if ra != rb:
                parent[ra] = rb
        for c in comps:
            for pname in c.ports:
                if (c.name, pname) not in connected:
                    raise AcausalModelError(
                        f"{type(c).__name__} '{c.name}': port '{pname}' is not connected; connect it to another "
                        "component's port (every physical port needs a connection)"
                    )
        by_name = {c.name: c for c in comps}
        sets: dict = {}
        for c in comps:
            for pname in c.ports:
                sets.setdefault(find((c.name, pname)), []).append(c.ports[pname])
        self.connection_sets = list(sets.values())
        port_set = {(p.component.name, p.name): i for i, s in enumerate(self.connection_sets) for p in s}
        self._check_ground(comps, port_set)
        self._assign_fluids(comps, port_set)
        self._check_parallel_sources(comps, port_set)

        eqs: list[sp.Expr] = []
        origins: list[str] = []
        for c in comps:
            for e in c.equations:
                eqs.append(e)
                origins.append(f"{type(c).__name__} '{c.name}'")
        for s in self.connection_sets:
            label = "the connection of " + ", ".join(f"{p.component.name}.{p.name}" for p in s)
            for p in s[1:]:
                eqs.append(p.potential - s[0].potential)
                origins.append(label)
            eqs.append(sp.Add(*[p.flow for p in s]))
            origins.append(label)
            for k in range(len(s[0].extra)):
                for p in s[1:]:
                    eqs.append(p.extra[k][0] - s[0].extra[k][0])
                    origins.append(label)
                eqs.append(sp.Add(*[p.extra[k][1] for p in s]))
                origins.append(label)
        self.eqs, self.origins = eqs, origins
        self.n_connection_eqs = sum(len(s) for s in self.connection_sets)
        self._ics = {v.symbol: (v.ic, v.ic_fixed, v) for v in self.var_info.values() if v.ic is not None}
        self._dermap: dict = {}  # state -> expression of its derivative
        for v in list(self.var_info):
            if self.ev.has_der(v):
                self._dermap[v] = self.ev.der(v)
        self._alias_elimination()
        self._processed = True
        self._timed("diagram_processing", start)
        del by_name

    def _check_ground(self, comps: list[Component], port_set: dict) -> None:
        """Every electrical circuit (components joined through their pins) needs a Ground."""
        parent: dict = {}

        def find(k):
            while parent.get(k, k) != k:
                k = parent[k]
            return k

        grounded = set()
        members: dict = {}
        for c in comps:
            eports = [p for p in c.ports.values() if p.domain == "electrical"]
            if not eports:
                continue
            groups = c.port_groups or [tuple(p.name for p in eports)]
            for g in groups:
                ids = [port_set[(c.name, pn)] for pn in g]
                for i in ids[1:]:
                    ri, r0 = find(i), find(ids[0])
                    if ri != r0:
                        parent[ri] = r0
            if c.is_reference:
                grounded.add(port_set[(c.name, eports[0].name)])
        for c in comps:
            for p in c.ports.values():
                if p.domain == "electrical":
                    members.setdefault(find(port_set[(c.name, p.name)]), []).append(f"{c.name}.{p.name}")
        ok = {find(g) for g in grounded}
        for root, ports in members.items():
            if root not in ok:
                raise AcausalModelError(
                    f"the electrical circuit of {', '.join(sorted(set(q.split('.')[0] for q in ports)))} has no "
                    f"Ground (a floating subcircuit): connect an electrical.Ground to one of its pins, e.g. "
                    f"'{ports[0]}'"
                )

    def _assign_fluids(self, comps: list[Component], port_set: dict) -> None:
        """Each fluid network (components joined through their fluid ports) needs one
        FluidProperties; its medium goes to every component of the network."""
        fluid_comps = [c for c in comps if any(p.domain == "fluid" for p in c.ports.values())]
        if not fluid_comps:
            return
        from .fluid import FluidProperties
        parent: dict = {}

        def find(k):
            while parent.get(k, k) != k:
                k = parent[k]
            return k

        for c in fluid_comps:
            ids = [port_set[(c.name, p.name)] for p in c.ports.values() if p.domain == "fluid"]
            for i in ids[1:]:
                ri, r0 = find(i), find(ids[0])
                if ri != r0:
                    parent[ri] = r0
        networks: dict = {}
        for c in fluid_comps:
            first = next(p.name for p in c.ports.values() if p.domain == "fluid")
            networks.setdefault(find(port_set[(c.name, first)]), []).append(c)
        for members in networks.values():
            props = [c for c in members if isinstance(c, FluidProperties)]
            names = ", ".join(sorted(c.name for c in members))
            if not props:
                c = members[0]
                port = next(p.name for p in c.ports.values() if p.domain == "fluid")
                raise AcausalModelError(
                    f"the fluid network of {names} has no FluidProperties: connect a fluid.FluidProperties(ev, "
                    f"fluid=...) to one of its ports, e.g. '{c.name}.{port}'")
            if len({id(p.fluid) for p in props}) > 1:
                raise AcausalModelError(
                    f"the fluid network of {names} has FluidProperties of different fluids "
                    f"({', '.join(f'{p.name}: {p.fluid.name}' for p in props)}); keep one")
            for c in members:
                if not hasattr(c, "set_fluid"):  # a custom component with fluid ports writes its own equations
                    continue
                c.set_fluid(props[0].fluid)
                for v in c.variables.values():
                    self.var_info[v.symbol] = v
                for p in c.parameters.values():
                    self.param_info[p.symbol] = p

    def _check_parallel_sources(self, comps: list[Component], port_set: dict) -> None:
        seen: dict = {}
        for c in comps:
            if not c.is_voltage_source:
                continue
            a, b = port_set[(c.name, "p")], port_set[(c.name, "n")]
            key = frozenset((a, b))
            if key in seen:
                o = seen[key]
                raise AcausalModelError(
                    f"{type(c).__name__} '{c.name}' (ports 'p', 'n') is in parallel with {type(o).__name__} "
                    f"'{o.name}': two ideal voltage sources across the same nodes over-determine the voltage; "
                    "put a resistor in series with one of them"
                )
            seen[key] = c

    def _is_var(self, s) -> bool:
        return isinstance(s, sp.Symbol) and s not in self.param_info and s not in self.input_info and s != self.ev.t

    def _alias_elimination(self) -> None:
        uf = _Sign()
        ZERO = "0"
        alias_eqs: set[int] = set()

        def as_signed(term):
            if self._is_var(term):
                return term, 1
            if term.is_Mul and len(term.args) == 2 and term.args[0] == -1 and self._is_var(term.args[1]):
                return term.args[1], -1
            return None

        def rank(v):  # the representative of a class: fixed IC, then derivative symbols, then states
            ic = self._ics.get(v)
            return (0 if ic is not None and ic[1] else 1, 0 if self.ev.base(v) is not None else 1,
                    0 if v in self._dermap else 1, v.name)

        def union(a, sa, b, sb) -> bool:
            # sa * a + sb * b = 0  (b None: sa * a = 0)
            ra, ta = uf.find(a)
            if b is None:
                rb, tb = ZERO, 1
            else:
                rb, tb = uf.find(b)
            # a = ta*ra, b = tb*rb:  sa*ta*ra = -sb*tb*rb
            if ra == rb:
                return False  # already related (a sign clash would mean zero; rare, left to the solver)
            if ra == ZERO:
                ra, rb, ta, tb, sa, sb = rb, ra, tb, ta, sb, sa
            rel = -sb * tb * sa * ta  # ra = rel * rb
            if rb != ZERO and rank(rb) > rank(ra):
                uf.parent[rb] = (ra, rel)
            else:
                uf.parent[ra] = (rb, rel)
            return True

        for i, e in enumerate(self.eqs):
            one = as_signed(e)
            if one is not None:
                union(one[0], one[1], None, 1)
                alias_eqs.add(i)
                continue
            if e.is_Add and len(e.args) == 2:
                a, b = as_signed(e.args[0]), as_signed(e.args[1])
                if a is not None and b is not None:
                    if union(a[0], a[1], b[0], b[1]):
                        alias_eqs.add(i)
        # Derivatives of aliased variables are aliased too (x = -y  =>  x' = -y').
        changed = True
        while changed:
            changed = False
            for v in list(uf.parent):
                r, s = uf.find(v)
                dv = self._dermap.get(v)
                if dv is None or not isinstance(dv, sp.Symbol):
                    continue
                if r == "0":
                    if union(dv, 1, None, 1):
                        changed = True
                    continue
                dr = self._dermap.get(r)
                if dr is None:
                    self._dermap[r] = dr = self.ev.der(r)
                if union(dv, 1, dr, -s):
                    changed = True
        subs = {}
        for v in list(uf.parent):
            r, s = uf.find(v)
            subs[v] = sp.Integer(0) if r == "0" else s * r
        # Initial conditions move to the representative.
        for v, (ic, fixed, var) in list(self._ics.items()):
            if v not in subs:
                continue
            target = subs[v]
            if target == 0:
                if fixed and ic != 0:
                    raise AcausalModelError(
                        f"{type(var.component).__name__} '{var.component.name}': the fixed initial value "
                        f"{var.local}={ic} contradicts the circuit, which holds it at 0 (e.g. it is grounded)"
                    )
                del self._ics[v]
                continue
            r = target if isinstance(target, sp.Symbol) else target.args[1]
            sign = 1 if isinstance(target, sp.Symbol) else -1
            value = sign * ic
            del self._ics[v]
            old = self._ics.get(r)
            if old is None or (fixed and not old[1]):
                self._ics[r] = (value, fixed, var)
            elif fixed and old[1] and abs(old[0] - value) > 1e-12 * (1 + abs(value)):
                ov = old[2]
                raise AcausalModelError(
                    f"fixed initial conditions conflict: {type(var.component).__name__} '{var.component.name}' "
                    f"{var.local}={ic} and {type(ov.component).__name__} '{ov.component.name}' {ov.local}={old[0]} "
                    "name the same quantity; fix only one of them"
                )
        new_eqs, new_origins = [], []
        for i, (e, o) in enumerate(zip(self.eqs, self.origins)):
            if i in alias_eqs:
                continue
            e2 = e.xreplace(subs) if subs else e
            if e2 == 0:
                continue
            if e2.is_number:
                raise AcausalModelError(f"an equation of {o} reduces to {e2} = 0 after alias elimination; "
                                        "the model is contradictory (check for shorted sources)")
            new_eqs.append(e2)
            new_origins.append(o)
        # Derivative relations follow the substitution.
        dermap = {}
        for v, d in self._dermap.items():
            if v in subs:
                continue
            dermap[v] = d.xreplace(subs) if not isinstance(d, int) else d
        self._dermap = dermap
        self.alias_map = subs
        self.eqs, self.origins = new_eqs, new_origins
        self._constant_elimination()

    def _constant_elimination(self) -> None:
        """Variables fixed by parameters (`a = c`, c free of variables and of t) are replaced by
        c and their derivatives by 0, so a FixedAngle or a constant source costs no index reduction."""
        t = self.ev.t
        consts: dict = {}
        changed = True
        while changed:
            changed = False
            keep_eqs, keep_origins = [], []
            for e, o in zip(self.eqs, self.origins):
                e = e.xreplace(consts) if consts else e
                vs = [s for s in e.free_symbols if self._is_var(s)]
                if len(vs) == 1 and not e.has(t) and not any(s in self.input_info for s in e.free_symbols):
                    a = vs[0]
                    coef = sp.diff(e, a)
                    rest = sp.expand(e - coef * a) if coef in (1, -1) else None
                    if rest is not None and not rest.has(a):
                        self._set_constant(a, -rest / coef, consts, o)
                        changed = True
                        continue
                if e == 0:
                    continue
                if e.is_number:
                    raise AcausalModelError(f"an equation of {o} reduces to {e} = 0; the model is contradictory")
                keep_eqs.append(e)
                keep_origins.append(o)
            self.eqs, self.origins = keep_eqs, keep_origins
        if consts:
            self._dermap = {v: sp.sympify(d).xreplace(consts) for v, d in self._dermap.items() if v not in consts}
            for v, value in consts.items():
                self.alias_map[v] = value
            for v, target in list(self.alias_map.items()):
                self.alias_map[v] = sp.sympify(target).xreplace(consts)

    def _set_constant(self, a, value, consts: dict, origin: str) -> None:
        consts[a] = value
        ic = self._ics.pop(a, None)
        if ic is not None:
            ic_value, fixed, var = ic
            vals = {p: sp.Float(float(np.asarray(info.value))) for p, info in self.param_info.items()
                    if np.ndim(info.value) == 0}
            actual = float(sp.sympify(value).xreplace(vals))
            if abs(actual - ic_value) > 1e-9 * (1 + abs(ic_value)):
                if fixed:
                    raise AcausalModelError(
                        f"{type(var.component).__name__} '{var.component.name}': the fixed initial value "
                        f"{var.local}={ic_value} contradicts {origin}, which holds it at {actual:g}")
                import warnings

                from .errors import AcausalInitializationWarning
                warnings.warn(
                    f"{type(var.component).__name__} '{var.component.name}': the initial value {var.local}={ic_value} "
                    f"(not fixed) is overridden by {origin}, which holds it at {actual:g}",
                    AcausalInitializationWarning, stacklevel=5)
        d = self._dermap.get(a)
        while isinstance(d, sp.Symbol) and d not in consts:  # the derivatives of a constant are 0
            consts[d] = sp.Integer(0)
            self._ics.pop(d, None)
            d = self._dermap.get(d)

    # ---------------------------------------------------------- stage 2
    def _derivative_expr(self, v):
        d = self._dermap.get(v)
        if d is None:
            d = self.ev.der(v)
            self._dermap[v] = d
        return d

    def _differentiate(self, e, origin: str) -> sp.Expr:
        out = sp.diff(e, self.ev.t) if e.has(self.ev.t) else sp.Integer(0)
        for s in e.free_symbols:
            if s == self.ev.t or s in self.param_info:
                continue
            if s in self.input_info:
                raise AcausalCompilerError(
                    f"index reduction needs the time derivative of the causal input '{self.input_info[s].port_name}' "
                    f"(an equation of {origin} is differentiated); make the source a parameter instead of an input, "
                    "or add a resistance/inertia so the model is index 1"
                )
            out += sp.diff(e, s) * self._derivative_expr(s)
        return out

    def index_reduction(self) -> None:
        if self._reduced:
            return
        self.diagram_processing()
        start = _time.perf_counter()
        eqs, origins = self.eqs, self.origins
        incidence = [set(s for s in e.free_symbols if self._is_var(s)) for e in eqs]
        states = set(self._dermap)
        all_vars = set().union(*incidence) | set(self._dermap)
        for d in list(self._dermap.values()):
            all_vars |= {s for s in sp.sympify(d).free_symbols if self._is_var(s)}
        unknowns = {v for v in all_vars if v not in states}
        if len(eqs) != len(unknowns):
            self._raise_count(eqs, origins, incidence, unknowns)
        der_of = {}  # derivative symbol -> state

        def is_highest(v):
            return v not in self._dermap

        def differentiate_var(v):
            d = self._derivative_expr(v)
            if not isinstance(d, sp.Symbol):
                raise AcausalCompilerError(
                    f"index reduction needs the derivative of {self._origin_of(v)}, which alias elimination "
                    "replaced by an expression; this model is not supported")
            der_of[d] = v
            return d

        def differentiate_eq(i):
            eqs.append(self._differentiate(eqs[i], origins[i]))
            origins.append(f"d/dt of an equation of {origins[i]}")
            incidence.append(set(s for s in eqs[-1].free_symbols if self._is_var(s)))
            return len(eqs) - 1

        n0 = len(eqs)
        with _deep_recursion():
            try:
                _, eq_der = pantelides(n0, incidence, is_highest, differentiate_eq, differentiate_var,
                                       max_rounds=4 * n0 + 10)
            except RuntimeError as exc:
                bad_eqs, bad_vars = exc.args[0]
                names = sorted({origins[i] for i in bad_eqs})
                raise AcausalModelError(
                    "the model is structurally singular (over-determined in part, under-determined elsewhere): "
                    f"the equations of {', '.join(names)} cannot be solved for their unknowns; check for "
                    "sources in parallel or in series, or a missing component") from None
        self.eq_der = eq_der
        self.n_differentiated = len(eqs) - n0
        self.dummy_derivatives: set = set()
        self._timed("pantelides", start)
        start = _time.perf_counter()
        dummies = self._dummy_derivatives(eqs, eq_der, der_of) if eq_der else set()
        self.dummy_derivatives = dummies
        inv = {d: s for s, d in self._dermap.items() if isinstance(d, sp.Symbol)}
        for d in dummies:
            self._dermap.pop(inv[d], None)
        self._timed("dummy_derivatives", start)
        start = _time.perf_counter()
        self._blt(eqs, origins, incidence)
        self._timed("blt", start)
        self._reduced = True

    def _raise_count(self, eqs, origins, incidence, unknowns) -> None:
        with _deep_recursion():
            assign = max_matching(incidence, allowed=lambda v: v in unknowns)
        if len(eqs) > len(unknowns):
            matched = set(assign.values())
            bad = sorted({origins[i] for i in range(len(eqs)) if i not in matched})
            raise AcausalModelError(
                f"the model is over-determined: {len(eqs)} equations for {len(unknowns)} unknowns; the equations "
                f"of {', '.join(bad)} have nothing left to solve for (sources in parallel? a source across a "
                "capacitor set to a fixed voltage?)")
        free = sorted({self._origin_of(v) for v in unknowns if v not in assign})
        raise AcausalModelError(
            f"the model is under-determined: {len(eqs)} equations for {len(unknowns)} unknowns; nothing determines "
            f"{', '.join(free)}; connect a source or reference (Ground, FixedAngle, ...) there")

    def _guess_values(self) -> dict:
        """A generic point for numeric pivoting: initial conditions where given, parameters at their
        defaults, other variables at distinct values in (0.5, 1.5)."""
        rng = np.random.default_rng(0)
        vals = {p: float(np.asarray(info.value).ravel()[0]) if np.size(info.value) else 0.0
                for p, info in self.param_info.items()}
        vals.update({u: info.default for u, info in self.input_info.items()})
        vals[self.ev.t] = 0.0
        for s, (ic, _f, _v) in self._ics.items():
            vals[s] = ic
        self._rng = rng
        return vals

    def _dummy_derivatives(self, eqs, eq_der, der_of) -> set:
        pre = {d: e for e, d in eq_der.items()}
        order = {}
        for i in range(len(eqs)):
            k, j = 0, i
            while j in pre:
                j = pre[j]
                k += 1
            order[i] = k
        max_order = max(order.values())
        guess = self._guess_values()
        inv = {d: s for s, d in self._dermap.items() if isinstance(d, sp.Symbol)}
        inv.update(der_of)
        selected_prev: list = []
        dummies: set = set()
        for level in range(max_order, 0, -1):
            G = [i for i in range(len(eqs)) if order[i] == level]
            cands = []
            for v in selected_prev:
                b = inv.get(v)
                if b is not None and b in inv and b not in cands:
                    cands.append(b)
            # highest derivatives in the equations that top their own chain at this level
            for i in G:
                if i in eq_der:
                    continue
                for s in sorted(eqs[i].free_symbols, key=lambda s: s.name):
                    if s in inv and s not in self._dermap and s not in cands:
                        cands.append(s)
            if len(cands) < len(G):
                raise AcausalCompilerError(
                    f"dummy-derivative selection found {len(cands)} candidates for {len(G)} differentiated "
                    "equations; this model's index reduction is not supported")
            jac = np.zeros((len(G), len(cands)))
            for a, i in enumerate(G):
                for b, v in enumerate(cands):
                    dexpr = sp.diff(eqs[i], v)
                    if dexpr == 0:
                        continue
                    vals = {s: guess.get(s, self._rng.uniform(0.5, 1.5)) for s in dexpr.free_symbols}
                    for s, val in vals.items():
                        guess.setdefault(s, val)
                    jac[a, b] = float(dexpr.xreplace({s: sp.Float(val) for s, val in vals.items()}))

            def pref(b):  # keep states with fixed initial values as states
                base = inv[cands[b]]
                ic = self._ics.get(base)
                return (1 if ic is not None and ic[1] else 0, -np.abs(jac[:, b]).max())

            chosen: list[int] = []
            for b in sorted(range(len(cands)), key=pref):
                trial = chosen + [b]
                if np.linalg.matrix_rank(jac[:, trial], tol=1e-10) == len(trial):
                    chosen = trial
                if len(chosen) == len(G):
                    break
            if len(chosen) < len(G):
                raise AcausalCompilerError(
                    "dummy-derivative selection: the Jacobian of the differentiated equations is singular at the "
                    "initial guess; give initial conditions that are not degenerate")
            cond = np.linalg.cond(jac[:, chosen])
            if cond > self.condition_number_threshold:
                import warnings

                warnings.warn(
                    f"dummy-derivative selection: the pivot on {', '.join(cands[b].name for b in chosen)} has "
                    f"condition number {cond:.3g} at the initial guess (above condition_number_threshold="
                    f"{self.condition_number_threshold:g}); the states kept may become a poor choice during the "
                    "run (states are not re-selected): fix the initial values of the states you want kept",
                    UserWarning, stacklevel=4)
            selected_prev = [cands[b] for b in chosen]
            dummies.update(selected_prev)
        return dummies

    def _blt(self, eqs, origins, incidence) -> None:
        states = list(self._dermap)
        state_set = set(states)
        unknowns = set()
        for inc in incidence:
            unknowns |= {v for v in inc if v not in state_set}
        for d in self._dermap.values():
            unknowns |= {s for s in sp.sympify(d).free_symbols if self._is_var(s) and s not in state_set}
        if len(unknowns) != len(eqs):
            self._raise_count(eqs, origins, [{v for v in inc if v in unknowns} for inc in incidence], unknowns)
        inc_u = [[v for v in inc if v in unknowns] for inc in incidence]
        with _deep_recursion():
            assign = max_matching(inc_u)
        if len(assign) != len(eqs):
            matched = set(assign.values())
            bad = sorted({origins[i] for i in range(len(eqs)) if i not in matched})
            raise AcausalModelError(
                "the model is structurally singular after index reduction: the equations of "
                f"{', '.join(bad)} cannot be matched to unknowns; check for sources in parallel or in series")
        eq_of = {i: v for v, i in assign.items()}
        succ = [[assign[v] for v in inc_u[i] if assign[v] != i] for i in range(len(eqs))]
        blocks = tarjan_scc(len(eqs), lambda i: succ[i])
        explicit: list[tuple] = []   # (symbol, expression), in evaluation order
        implicit_vars: list = []
        residuals: list = []
        for block in blocks:
            vs = [eq_of[i] for i in block]
            es = [eqs[i] for i in block]
            if len(block) == 1:
                v, e = vs[0], es[0]
                a = sp.diff(e, v)
                if a != 0 and not a.has(v):
                    explicit.append((v, sp.cancel(-e.xreplace({v: 0}) / a) if a != 1 and a != -1
                                     else -e.xreplace({v: 0}) / a))
                    continue
            elif len(block) <= _MAX_SYMBOLIC_BLOCK:
                A = sp.Matrix([[sp.diff(e, v) for v in vs] for e in es])
                if not any(A[i, j].has(*vs) for i in range(A.rows) for j in range(A.cols)):
                    b = sp.Matrix([-e.xreplace({v: 0 for v in vs}) for e in es])
                    try:
                        sol = A.LUsolve(b)
                        ok = all(not x.has(sp.nan, sp.zoo) for x in sol)
                    except (ValueError, ZeroDivisionError, sp.matrices.common.NonInvertibleMatrixError):
                        ok = False
                    if ok:
                        explicit.extend(zip(vs, sol))
                        continue
            implicit_vars.extend(vs)
            residuals.extend(es)
        self.blocks = blocks
        self.explicit = explicit
        self.implicit_vars = implicit_vars
        self.residuals = residuals
        self.states = states

    # ---------------------------------------------------------- stage 3
    def generate_acausal_system(self, name: str = "acausal_system"):
        from .codegen import build_model
        from .system import AcausalSystem

        self.index_reduction()
        start = _time.perf_counter()
        model = build_model(self)
        self.sed = model.sed
        self._timed("codegen", start)
        start = _time.perf_counter()
        z0 = model.consistent_initial_state()
        self._timed("initialization", start)
        start = _time.perf_counter()
        system = AcausalSystem(model, z0, name=name)
        self._timed("leaf_system", start)
        return system
