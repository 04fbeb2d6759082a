"""The ODE solvers and their registry: one table, name -> solver, that every
consumer reads (`SimulatorOptions` and its aliases, the model spec's and the MCP
simulate tool's `method` choices, the docs).

Adding a solver: write its module (a `Solver` subclass, see `base.py`), add one
`SolverEntry` to `SOLVERS` below, and test it in tests/simulation/test_solvers.py.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from .base import Solver

__all__ = ["Solver", "SolverEntry", "SOLVERS", "SOLVER_NAMES", "SOLVER_ALIASES", "make_solver", "solver_table"]


@dataclasses.dataclass(frozen=True)
class SolverEntry:
    """One solver: how to build it from the options, its other accepted names, one line of docs."""

    build: Callable[[Any, Any, bool], Solver]  # (options, mass_matrix, reverse) -> solver
    aliases: tuple[str, ...]
    summary: str


def _dopri5(options, mass, reverse):
    from .dopri5 import Dopri5

    return Dopri5()


def _tsit5(options, mass, reverse):
    from .tsit5 import Tsit5

    return Tsit5()


def _rk4(options, mass, reverse):
    from .rk4 import RK4

    return RK4(options.max_minor_step_size or 0.01)


def _bdf(options, mass, reverse):
    from .bdf import BDF

    return BDF(mass, fixed_newton=reverse)


SOLVERS: dict[str, SolverEntry] = {
    "dopri5": SolverEntry(_dopri5, ("rk45", "non-stiff"), "Dormand-Prince 5(4), adaptive, 4th-order dense output."),
    "tsit5": SolverEntry(_tsit5, (), "Tsitouras 5(4), adaptive, 4th-order dense output."),
    "rk4": SolverEntry(_rk4, (), "Classical RK4 at a fixed step (max_minor_step_size, 0.01 s by default)."),
    "bdf": SolverEntry(_bdf, ("stiff",), "Variable-order BDF 1-5 for stiff systems and DAEs (mass matrices)."),
}

# "auto": BDF for a model with a mass matrix, Dopri5 otherwise (`options.resolve_solver_name`).
SOLVER_NAMES: tuple[str, ...] = ("auto", *SOLVERS)
SOLVER_ALIASES: dict[str, str] = {"auto": "auto", "default": "auto"} | {
    alias: name for name, entry in SOLVERS.items() for alias in (name, *entry.aliases)}


def make_solver(name: str, options, mass_matrix, reverse: bool = False) -> Solver:
    """The solver `name` (a key of SOLVERS, already resolved from its alias) for these options."""
    return SOLVERS[name].build(options, mass_matrix, reverse)


def solver_table() -> str:
    """The Markdown table of the solvers (name, other names, summary) that docs/runners.md carries."""
    rows = ["| Solver | Also accepted | Method |", "|---|---|---|",
            '| `"auto"` | `"default"` | BDF for a model with a mass matrix, Dopri5 otherwise. |']
    for name, entry in SOLVERS.items():
        aliases = ", ".join(f'`"{a}"`' for a in entry.aliases) or "-"
        rows.append(f'| `"{name}"` | {aliases} | {entry.summary} |')
    return "\n".join(rows) + "\n"
