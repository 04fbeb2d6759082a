"""Frequency and time responses, margins, poles and zeros against python-control and SciPy."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest
import scipy.signal

from jaxonomy.analysis import (
    bode_data,
    frequency_response,
    impulse_response,
    linearize,
    margins,
    nyquist_data,
    pole_zero_map,
    step_response,
)
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import LTISystem, LTISystemDiscrete, TransferFunction

PLANTS = {
    "siso": (np.array([[0.0, 1.0], [-4.0, -0.8]]), np.array([[0.0], [2.0]]), np.array([[1.0, 0.5]]),
             np.array([[0.0]])),
    "feedthrough": (np.array([[-1.0]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[0.5]])),
    "mimo": (np.array([[0.0, 1.0, 0.0], [-2.0, -0.5, 1.0], [0.0, -1.0, -3.0]]),
             np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 2.0]]), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -1.0]]),
             np.array([[0.0, 0.1], [0.3, 0.0]])),
}
OMEGA = np.logspace(-2, 2, 50)


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_frequency_response_matches_python_control(name):
    A, B, C, D = PLANTS[name]
    fr = frequency_response((A, B, C, D), OMEGA)
    ref = control.frequency_response(control.ss(A, B, C, D), OMEGA, squeeze=False)
    np.testing.assert_allclose(fr.response, np.moveaxis(ref.frdata, -1, 0), rtol=1e-10, atol=1e-13)
    bd = bode_data((A, B, C, D), OMEGA)
    np.testing.assert_allclose(bd.magnitude, np.moveaxis(ref.magnitude, -1, 0), rtol=1e-10)
    # Phases agree up to whole turns (both are unwrapped, possibly from different branches).
    turns = (bd.phase_deg - np.degrees(np.moveaxis(ref.phase, -1, 0))) / 360.0
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-10)
    ny = nyquist_data((A, B, C, D), OMEGA)
    np.testing.assert_allclose(ny.real + 1j * ny.imag, fr.response, rtol=1e-14)


def test_discrete_frequency_response_and_the_block_forms():
    A, B, C, D = PLANTS["siso"]
    sysd = control.c2d(control.ss(A, B, C, D), 0.05)
    block = LTISystemDiscrete(sysd.A, sysd.B, sysd.C, sysd.D, dt=0.05, name="d")
    w = np.linspace(0.1, np.pi / 0.05, 40)
    fr = frequency_response(block, w)
    ref = control.frequency_response(sysd, w, squeeze=False)
    np.testing.assert_allclose(fr.response, np.moveaxis(ref.frdata, -1, 0), rtol=1e-10)
    tf = TransferFunction([1.0, 3.0], [1.0, 2.0, 10.0], name="tf")
    np.testing.assert_allclose(frequency_response(tf, OMEGA).siso(),
                               (1j * OMEGA + 3.0) / ((1j * OMEGA) ** 2 + 2.0j * OMEGA + 10.0), rtol=1e-12)
    assert frequency_response(tf).omega.size == 1000  # default grid


LOOPS = {
    "type1_third_order": ([2.0], np.polymul([1.0, 0.0], np.polymul([1.0, 1.0], [1.0, 2.0]))),
    "cubed_lag": ([4.0], np.polymul([1.0, 1.0], np.polymul([1.0, 1.0], [1.0, 1.0]))),
    "lead": ([20.0, 40.0], np.polymul([1.0, 0.0], np.polymul([1.0, 10.0], [1.0, 1.0]))),
    "resonant": ([1.0, 0.5], np.polymul([1.0, 0.1, 4.0], [1.0, 2.0])),
    "unstable_margin": ([30.0], np.polymul([1.0, 1.0], np.polymul([1.0, 2.0], [1.0, 3.0]))),
}


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_margins_match_python_control(name):
    num, den = LOOPS[name]
    m = margins(scipy.signal.TransferFunction(num, den))
    gm, pm, wcg, wcp = control.margin(control.tf(num, den))
    for ours, ref in ((m.gain_margin, gm), (m.phase_margin, pm), (m.phase_crossover_frequency, wcg),
                      (m.gain_crossover_frequency, wcp)):
        if np.isfinite(ref):
            assert ours == pytest.approx(ref, rel=1e-8, abs=1e-10)
        else:
            assert not np.isfinite(ours)


def test_margins_of_a_discrete_loop_and_of_a_linearised_diagram():
    sysd = control.c2d(control.tf([2.0], [1.0, 3.0, 2.0, 0.0]), 0.1)
    ours = margins(control.ss(sysd))
    with warnings.catch_warnings():  # python-control falls back to its frequency-grid method here
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, wcg, wcp = control.margin(sysd)
    assert (ours.gain_margin, ours.phase_margin) == pytest.approx((gm, pm), rel=1e-8)
    assert (ours.phase_crossover_frequency, ours.gain_crossover_frequency) == pytest.approx((wcg, wcp), rel=1e-8)
    # 1/(s+1)^3 under gain 4: the phase crosses -180 at sqrt(3) where |L| = 4/8, so GM = 2.
    plant = TransferFunction([4.0], [1.0, 3.0, 3.0, 1.0], name="plant")
    m = margins(linearize(plant, u0=0.0))
    assert m.gain_margin == pytest.approx(2.0, rel=1e-12)
    assert m.phase_crossover_frequency == pytest.approx(np.sqrt(3.0), rel=1e-12)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(2.0))
    with pytest.raises(ParameterError, match="single-input single-output"):
        margins(PLANTS["mimo"])


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_step_response_matches_python_control(name):
    A, B, C, D = PLANTS[name]
    t = np.linspace(0.0, 8.0, 161)
    ours = step_response((A, B, C, D), t)
    ref = control.step_response(control.ss(A, B, C, D), t, squeeze=False)
    np.testing.assert_allclose(ours.outputs, np.moveaxis(ref.outputs, -1, 0), rtol=1e-8, atol=1e-10)


def test_step_and_impulse_against_scipy_and_discrete():
    A, B, C, D = PLANTS["siso"]
    t = np.linspace(0.0, 5.0, 101)
    _, y = scipy.signal.step((A, B, C, D), T=t)
    np.testing.assert_allclose(step_response((A, B, C, D), t).siso(), y, rtol=1e-8, atol=1e-10)
    ref = control.impulse_response(control.ss(A, B, C, D), t, squeeze=False)
    np.testing.assert_allclose(impulse_response((A, B, C, D), t).outputs, np.moveaxis(ref.outputs, -1, 0),
                               rtol=1e-8, atol=1e-10)
    sysd = control.c2d(control.ss(*PLANTS["mimo"]), 0.1)
    tk = np.arange(30) * 0.1
    ref = control.step_response(sysd, tk, squeeze=False)
    np.testing.assert_allclose(step_response(sysd, tk).outputs, np.moveaxis(ref.outputs, -1, 0), atol=1e-12)
    _, (y0, y1) = scipy.signal.dimpulse((sysd.A, sysd.B, sysd.C, sysd.D, 0.1), t=tk)
    ours = impulse_response(sysd, tk).outputs
    np.testing.assert_allclose(ours[:, :, 0], y0, atol=1e-12)
    np.testing.assert_allclose(ours[:, :, 1], y1, atol=1e-12)
    default = step_response(LTISystem(-2.0, 2.0, 1.0, 0.0, name="lag"))
    assert default.time[-1] == pytest.approx(3.5) and default.siso()[-1] == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ParameterError, match="uniformly spaced"):
        step_response((A, B, C, D), [0.0, 0.1, 0.5])


def test_poles_and_zeros():
    num, den = [1.0, 3.0, 2.0], [1.0, 6.0, 11.0, 6.0, 0.5]
    pz = pole_zero_map(scipy.signal.TransferFunction(num, den))
    ref = control.tf(num, den)
    np.testing.assert_allclose(np.sort_complex(pz.poles), np.sort_complex(control.poles(ref)), atol=1e-10)
    np.testing.assert_allclose(pz.zeros, np.sort_complex(control.zeros(ref)), atol=1e-10)
    # A square MIMO system with a known transmission zero: G = diag((s+2)/(s+1), 1/(s+3)) has a zero at -2.
    A = np.diag([-1.0, -3.0])
    B = np.eye(2)
    C = np.diag([1.0, 1.0])
    D = np.diag([1.0, 0.0])
    pz = pole_zero_map((A, B, C, D))
    np.testing.assert_allclose(pz.zeros, [-2.0], atol=1e-10)
    np.testing.assert_allclose(np.sort(pz.poles.real), [-3.0, -1.0])
    assert pole_zero_map(PLANTS["siso"] + (None,)).dt is None
