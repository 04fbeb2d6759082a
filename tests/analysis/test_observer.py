"""`with_observer`: a Luenberger observer on a discretised double integrator
converges to the plant's state, which is checked against the closed form."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

import jaxonomy as jx
from jaxonomy.analysis import with_observer
from jaxonomy.framework.errors import BuilderError
from jaxonomy.library import Constant, Gain, LTISystem, Luenberger

DT = 0.05
A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])


def _observer():
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, np.zeros((1, 1))), DT, method="zoh")
    # Observer poles at 0.6 and 0.7 (place on the transposed system).
    L = scipy.signal.place_poles(Ad.T, Cd.T, [0.6, 0.7]).gain_matrix.T
    return Luenberger(DT, Ad, Bd, Cd, L, D=Dd, x_hat_0=np.array([1.0, -1.0]), name="obs")


def test_estimate_converges_to_the_plant_state():
    plant = LTISystem(A, B, C, np.zeros((1, 1)), initialize_states=np.array([0.0, 0.0]), name="plant")
    combo = with_observer(plant, _observer(), name="po")
    assert [p.name for p in combo.output_ports] == ["y", "x_hat"]
    builder = jx.DiagramBuilder()
    builder.add(combo)
    u = builder.add(Constant(np.array([0.5]), name="u"))
    builder.connect(u.output_ports[0], combo.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 2.0), jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"x_hat": combo.output_ports[1], "y": combo.output_ports[0]})
    t_end = res.time[-1]
    # The plant under u = 0.5 from rest: position 0.25 t^2, velocity 0.5 t.
    assert np.asarray(res.outputs["y"])[-1, 0] == pytest.approx(0.25 * t_end**2, rel=1e-8)
    x_hat = np.asarray(res.outputs["x_hat"])[-1]
    # After 40 samples the error has shrunk by about 0.7^40 ~ 6e-7 of its start (~1).
    assert x_hat == pytest.approx([0.25 * t_end**2, 0.5 * t_end], abs=5e-2)
    first = np.asarray(res.outputs["x_hat"])[0]
    assert first == pytest.approx([1.0, -1.0])


def test_bad_ports_are_named():
    plant = LTISystem(A, B, C, np.zeros((1, 1)), name="plant")
    with pytest.raises(BuilderError, match="plant_y_port=3 is out of range; 'plant' has 1"):
        with_observer(plant, _observer(), plant_y_port=3)
    with pytest.raises(BuilderError, match="needs inputs \\(u, y\\)"):
        with_observer(plant, Gain(2.0, name="g"))
