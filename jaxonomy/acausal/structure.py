"""Graph algorithms of the structural analysis: bipartite matching, Pantelides'
index reduction, and the strongly connected components that order the BLT blocks.

The functions work on plain indices (equations) and hashable variables, so they
know nothing of sympy."""

from __future__ import annotations

from typing import Callable, Hashable, Iterable, Sequence

__all__ = ["max_matching", "pantelides", "tarjan_scc"]


def _augment(eq: int, incidence: Sequence[Iterable[Hashable]], assign: dict, visited: set,
             allowed: Callable[[Hashable], bool]) -> bool:
    """Look for an augmenting path from equation `eq` (depth-first)."""
    cand = [v for v in incidence[eq] if allowed(v)]
    for v in cand:
        if v not in assign:
            assign[v] = eq
            return True
    for v in cand:
        if v not in visited:
            visited.add(v)
            if _augment(assign[v], incidence, assign, visited, allowed):
                assign[v] = eq
                return True
    return False


def max_matching(incidence: Sequence[Iterable[Hashable]], allowed: Callable[[Hashable], bool] = lambda v: True,
                 ) -> dict:
    """A maximum matching `{variable: equation}` (augmenting paths, cheap first pass)."""
    assign: dict = {}
    # Greedy first: a variable of its own for each equation that has one free.
    for e, vars_ in enumerate(incidence):
        for v in vars_:
            if allowed(v) and v not in assign:
                assign[v] = e
                break
    matched_eqs = set(assign.values())
    for e in range(len(incidence)):
        if e not in matched_eqs:
            _augment(e, incidence, assign, set(), allowed)
    return assign


def pantelides(n_eqs: int, incidence: list[set], is_highest: Callable[[Hashable], bool],
               differentiate_eq: Callable[[int], int], differentiate_var: Callable[[Hashable], Hashable],
               max_rounds: int) -> tuple[dict, dict[int, int]]:
    """Pantelides' algorithm. `incidence` grows as equations are differentiated
    (`differentiate_eq(i)` appends the derivative of equation i and returns its index;
    `differentiate_var(v)` returns v's derivative, creating it). Returns the matching
    of highest derivatives to equations and `{equation: its derivative}`.

    Raises `RuntimeError((equations, variables))` when an equation cannot be matched after
    `max_rounds` differentiations (the system is structurally singular)."""
    assign: dict = {}
    eq_der: dict[int, int] = {}
    rounds = 0
    for k in range(n_eqs):
        i = k
        while True:
            visited: set = set()
            colored_eqs: list[int] = []
            if _augment_colored(i, incidence, assign, visited, colored_eqs, is_highest):
                break
            rounds += 1
            if rounds > max_rounds:
                raise RuntimeError((sorted(set(colored_eqs)), list(visited)))
            for v in list(visited):
                differentiate_var(v)
            for e in sorted(set(colored_eqs)):
                if e not in eq_der:
                    eq_der[e] = differentiate_eq(e)
            for v in list(visited):
                if v in assign:
                    assign[differentiate_var(v)] = eq_der[assign[v]]
            i = eq_der[i]
    return assign, eq_der


def _augment_colored(eq: int, incidence, assign: dict, visited: set, colored: list, allowed) -> bool:
    colored.append(eq)
    cand = [v for v in incidence[eq] if allowed(v)]
    for v in cand:
        if v not in assign:
            assign[v] = eq
            return True
    for v in cand:
        if v not in visited:
            visited.add(v)
            if _augment_colored(assign[v], incidence, assign, visited, colored, allowed):
                assign[v] = eq
                return True
    return False


def tarjan_scc(n: int, successors: Callable[[int], Iterable[int]]) -> list[list[int]]:
    """Strongly connected components; each component comes after those it depends on
    (an edge i -> j means "i uses j")."""
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    out: list[list[int]] = []
    counter = 0
    for root in range(n):
        if root in index:
            continue
        work = [(root, iter(successors(root)))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            pushed = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(successors(w))))
                    pushed = True
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            if pushed:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                out.append(comp)
    return out
