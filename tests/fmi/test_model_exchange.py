"""ModelicaFMUME (model exchange, our solvers and event search) against closed forms, our native blocks
and fmpy.simulate_fmu (CVode)."""

from __future__ import annotations

import fmpy
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import jaxonomy as jx
from jaxonomy.fmi import ModelicaFMUME
from jaxonomy.framework.errors import BlockInitializationError
from jaxonomy.library import VanDerPol

TIGHT = jx.SimulatorOptions(rtol=1e-8, atol=1e-10)
VERSIONS = ["fmi2", pytest.param("fmi3", marks=pytest.mark.slow)]


def _run(blk, tf, names, options=TIGHT):
    ports = {p.name: p for p in blk.output_ports}
    return jx.simulate(blk, blk.create_context(), (0.0, tf), options=options,
                       recorded_signals={n: ports[n] for n in names})


def _fmpy(path, tf, names):
    return fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                             stop_time=tf, output_interval=tf / 2000, output=names)


def _at(ref, name, times):
    """fmpy's output on its fine grid, read at our step times (cubic: error far below the tolerances)."""
    return CubicSpline(ref["time"], ref[name])(times)


@pytest.mark.parametrize("version", VERSIONS)
def test_dahlquist_matches_the_closed_form_and_fmpy(fmu, version):
    path = fmu(version, "Dahlquist")
    blk = ModelicaFMUME(path, name="dq", parameters={"k": 0.7})
    res = _run(blk, 10.0, ["x"])
    np.testing.assert_allclose(res.outputs["x"], np.exp(-0.7 * res.time), rtol=0, atol=1e-6)
    ref = fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                            stop_time=10.0, output_interval=0.005, output=["x"], start_values={"k": 0.7})
    np.testing.assert_allclose(res.outputs["x"], _at(ref, "x", res.time), rtol=0, atol=1e-6)


@pytest.mark.parametrize("version", VERSIONS)
def test_bouncing_ball_bounces_at_the_closed_form_times(fmu, version):
    path = fmu(version, "BouncingBall")
    blk = ModelicaFMUME(path, name="bb")
    res = _run(blk, 2.0, ["h", "v"])
    v = np.asarray(res.outputs["v"])
    jumps = np.nonzero(np.diff(v) > 0.1)[0]
    g, e, h0 = 9.81, 0.7, 1.0
    t1 = np.sqrt(2 * h0 / g)
    expected = t1 + np.concatenate([[0.0], np.cumsum(2 * e ** np.arange(1, 8) * g * t1 / g)])
    expected = expected[expected < 2.0]
    assert len(jumps) == len(expected) >= 4
    np.testing.assert_allclose(res.time[jumps], expected, rtol=0, atol=1e-9)
    # Our event search against fmpy's (CVode with its root finding, no closed form there): the same bounces.
    ref = _fmpy(path, 2.0, ["h", "v"])
    ref_jumps = ref["time"][np.nonzero(np.diff(ref["v"]) > 0.1)[0]]
    np.testing.assert_allclose(res.time[jumps], ref_jumps, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_stair_counts_at_whole_seconds(fmu, version):
    blk = ModelicaFMUME(fmu(version, "Stair"), name="st")
    res = _run(blk, 5.5, ["counter"])
    c = np.asarray(res.outputs["counter"])
    steps = np.nonzero(np.diff(c))[0]
    np.testing.assert_allclose(res.time[steps], [1, 2, 3, 4, 5], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.time[steps + 1], [1, 2, 3, 4, 5], rtol=0, atol=1e-9)
    assert c[0] == 1 and c[-1] == 6


@pytest.mark.slow
@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_van_der_pol_matches_our_native_block_and_fmpy(fmu, version):
    path = fmu(version, "VanDerPol")
    blk = ModelicaFMUME(path, name="vdp")
    res = _run(blk, 10.0, ["x0", "x1"])
    native = VanDerPol(mu=1.0, x0=(2.0, 0.0), name="native")
    nat = jx.simulate(native, native.create_context(), (0.0, 10.0), options=TIGHT,
                      recorded_signals={"x": native.output_ports[0]})
    x_nat = np.asarray(nat.outputs["x"])
    # The same equations and solver: the same steps, so the values agree at every recorded time.
    assert len(nat.time) == len(res.time)
    np.testing.assert_allclose(res.outputs["x0"], x_nat[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.outputs["x1"], x_nat[:, 1], rtol=0, atol=1e-9)
    ref = _fmpy(path, 10.0, ["x0", "x1"])
    np.testing.assert_allclose(res.outputs["x0"], _at(ref, "x0", res.time), rtol=0, atol=1e-5)


def test_model_exchange_errors(fmu):
    with pytest.raises(BlockInitializationError, match="provides neither co-simulation nor model exchange"):
        ModelicaFMUME(fmu("fmi3", "Clocks"), name="c")
    with pytest.raises(BlockInitializationError, match="cannot set FMU parameter 'q'"):
        ModelicaFMUME(fmu("fmi2", "Dahlquist"), name="c", parameters={"q": 1.0})
