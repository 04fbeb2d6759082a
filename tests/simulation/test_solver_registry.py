"""The solver registry is the one list of solvers: options, aliases and the model spec read it."""

from __future__ import annotations

import typing

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import OptionsError
from jaxonomy.models.spec import SolverSpec
from jaxonomy.simulation.options import SOLVER_ALIASES, resolve_solver_name
from jaxonomy.simulation.solvers import SOLVER_NAMES, SOLVERS, Solver, make_solver


def test_every_registered_solver_is_a_solver_and_integrates_a_decay():
    blk = jx.library.Integrator(1.0, name="x")
    b = jx.DiagramBuilder()
    g, i = b.add(jx.library.Gain(-1.0, name="g")), b.add(blk)
    b.connect(i.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], i.input_ports[0])
    d = b.build()
    for name in SOLVERS:
        solver = make_solver(name, jx.SimulatorOptions(), None)
        assert isinstance(solver, Solver) and solver.order >= 4
        opts = jx.SimulatorOptions(ode_solver_method=name, rtol=1e-8, atol=1e-10, max_minor_step_size=0.01)
        x = jx.simulate(d, d.create_context(), (0.0, 1.0), options=opts).context[i.system_id].continuous_state
        assert float(x) == pytest.approx(np.exp(-1.0), rel=1e-6), name


def test_aliases_and_the_spec_choices_derive_from_the_registry():
    assert SOLVER_NAMES == ("auto", *SOLVERS)
    assert set(SOLVER_ALIASES.values()) == set(SOLVER_NAMES)
    assert {SOLVER_ALIASES[a] for e in SOLVERS.values() for a in e.aliases} <= set(SOLVERS)
    assert typing.get_args(SolverSpec.model_fields["method"].annotation) == SOLVER_NAMES
    assert resolve_solver_name("RK45", False) == "dopri5" and resolve_solver_name("auto", True) == "bdf"
    with pytest.raises(OptionsError, match=r"ode_solver_method='euler' is not known; use one of \['auto', 'bdf'"):
        resolve_solver_name("euler", False)


def test_the_solver_base_class_states_the_protocol():
    class Incomplete(Solver):
        order, adaptive, fsal = 1, False, False

        def init(self, rhs, t0, x0):
            return None

    with pytest.raises(TypeError, match="abstract"):
        Incomplete()


def test_the_docs_carry_the_registry_table():
    import pathlib

    from jaxonomy.simulation.solvers import solver_table

    docs = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "runners.md").read_text()
    assert solver_table() in docs, "docs/runners.md: paste jaxonomy.simulation.solvers.solver_table() under '## Solvers'"
    for name, entry in SOLVERS.items():
        assert f'| `"{name}"` |' in solver_table() and entry.summary in solver_table()


def test_tolerance_defaults_come_from_one_place():
    from jaxonomy.simulation import options
    from jaxonomy.simulation.runners import ODESolverOptions

    assert (jx.SimulatorOptions().rtol, jx.SimulatorOptions().atol) == (options.DEFAULT_RTOL, options.DEFAULT_ATOL)
    assert (SolverSpec().rtol, SolverSpec().atol) == (options.DEFAULT_RTOL, options.DEFAULT_ATOL)
    assert (ODESolverOptions().rtol, ODESolverOptions().atol) == (options.ODE_SOLVER_DEFAULT_RTOL,
                                                                  options.ODE_SOLVER_DEFAULT_ATOL)
