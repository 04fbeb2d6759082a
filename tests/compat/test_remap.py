"""Jaxonomy 3.1 compatibility: foreign exceptions at the entry points become
`SimulationError`s naming the block (API-GAPS.md section 1, remapping)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy import library as lib
from jaxonomy.framework.errors import BlockRuntimeError, SimulationError


class BadIndex(jx.LeafSystem):
    """Its output picks item 3 of a 2-item list: an IndexError at trace time."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u: [u[0], u[1]][3])


class Raises(jx.LeafSystem):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.declare_output_port(self._out, requires_inputs=False)

    def _out(self, t, s):
        raise BlockRuntimeError(message="sensor offline", system=self)


def _diagram(block):
    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(jnp.array([1.0, 2.0]), name="c"))
    bad = b.add(block)
    if bad.input_ports:
        b.connect(c.output_ports[0], bad.input_ports[0])
    return b.build(), bad


def test_foreign_error_becomes_simulation_error_naming_the_block(monkeypatch):
    monkeypatch.delenv("JAXONOMY_VERBOSE_TRACEBACK", raising=False)
    d, bad = _diagram(BadIndex(name="picker"))
    with pytest.raises(SimulationError) as info:
        jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"y": bad.output_ports[0]})
    err = info.value
    assert "BadIndex 'picker'" in str(err) and "JAXONOMY_VERBOSE_TRACEBACK" in str(err)
    assert isinstance(err, IndexError) and isinstance(err.cause, IndexError)
    assert err.block is bad


def test_verbose_traceback_lets_the_original_through(monkeypatch):
    monkeypatch.setenv("JAXONOMY_VERBOSE_TRACEBACK", "1")
    d, bad = _diagram(BadIndex(name="picker"))
    with pytest.raises(IndexError) as info:
        jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"y": bad.output_ports[0]})
    assert not isinstance(info.value, SimulationError)


def test_jaxonomy_errors_are_not_wrapped(monkeypatch):
    monkeypatch.delenv("JAXONOMY_VERBOSE_TRACEBACK", raising=False)
    d, bad = _diagram(Raises(name="sensor"))
    with pytest.raises(BlockRuntimeError, match="sensor offline in block sensor") as info:
        jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"y": bad.output_ports[0]})
    assert not isinstance(info.value, SimulationError)


def test_simulate_batch_and_simulator_remap(monkeypatch):
    monkeypatch.delenv("JAXONOMY_VERBOSE_TRACEBACK", raising=False)
    d, bad = _diagram(BadIndex(name="picker"))
    with pytest.raises(SimulationError, match="BadIndex 'picker'"):
        jx.simulate_batch(d, (0.0, 1.0), {"c.value": np.ones((2, 2))}, recorded_signals={"y": bad.output_ports[0]})
    sim = jx.Simulator(d, recorded_signals={"y": bad.output_ports[0]})
    with pytest.raises(SimulationError, match="BadIndex 'picker'"):
        sim.advance_to(1.0, d.create_context())
