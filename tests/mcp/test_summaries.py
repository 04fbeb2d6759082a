"""Signal summaries against the analytic step response of a second-order system; downsampling; rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcp_server.summaries import downsample, rnd, summarize, summarize_signal


def _second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    return 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta**2)


def test_step_metrics_match_the_analytic_second_order_response():
    zeta, wn = 0.3, 2.0
    t = np.linspace(0.0, 30.0, 30001)
    s = summarize(t, _second_order(t, zeta, wn))
    assert s["overshoot_percent"] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
                                                   rel=1e-3)
    assert s["final"] == pytest.approx(1.0, abs=1e-6)
    assert s["mean"] == pytest.approx(1.0, abs=0.05)
    # 2% settling: the last time |y - 1| > 0.02, found on a fine grid
    y = _second_order(t, zeta, wn)
    assert s["settling_time"] == pytest.approx(t[np.nonzero(np.abs(y - 1) > 0.02)[0][-1] + 1], abs=2e-3)
    i10, i90 = np.argmax(y >= 0.1), np.argmax(y >= 0.9)
    assert s["rise_time"] == pytest.approx(t[i90] - t[i10], abs=2e-3)


def test_metrics_are_left_out_where_they_mean_nothing():
    t = np.linspace(0.0, 10.0, 1001)
    assert "settling_time" not in summarize(t, np.sin(3 * t))  # never settles
    assert "overshoot_percent" not in summarize(t, np.full_like(t, 2.0))  # never moves
    bad = summarize(t, np.where(t > 5, np.nan, 1.0))
    assert bad["nonfinite"] is True and bad["min"] is None


def test_vector_signals_give_one_summary_per_component():
    t = np.linspace(0.0, 1.0, 11)
    out = summarize_signal("plant.out_0", t, np.stack([t, 2 * t], axis=1))
    assert set(out) == {"plant.out_0[0]", "plant.out_0[1]"} and out["plant.out_0[1]"]["max"] == 2.0
    big = summarize_signal("x", t, np.ones((11, 20)))
    assert list(big) == ["x (norm of 20)"]


def test_downsample_keeps_ends_and_extremes():
    t = np.linspace(0.0, 1.0, 10001)
    y = np.sin(40 * t)
    ts, ys = downsample(t, y, 200)
    assert len(ts) <= 200 and ts[0] == 0.0 and ts[-1] == 1.0
    assert ys.max() == pytest.approx(1.0, abs=1e-3) and ys.min() == pytest.approx(-1.0, abs=1e-3)
    assert np.all(np.diff(ts) >= 0)


def test_rounding():
    assert rnd(1.23456789) == 1.23457 and rnd(float("nan")) is None and rnd(0.0) == 0.0 and rnd(-1e-20) == -1e-20


def test_statistics_are_time_weighted_over_every_sample():
    # sin on a non-uniform grid: time-weighted mean 0 and rms 1/sqrt(2) over whole periods, where the
    # plain sample mean of a grid dense on one half would be biased.
    t = np.concatenate([np.linspace(0, np.pi, 2001), np.linspace(np.pi, 2 * np.pi, 101)[1:]])
    s = summarize(t, np.sin(t))
    assert s["mean"] == pytest.approx(0.0, abs=1e-3)
    assert s["rms"] == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    assert s["std"] == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    assert s["peak_time"] == pytest.approx(np.pi / 2, abs=2e-3)


def test_jumps_crossings_and_settling_from_the_start_of_the_step():
    # A first-order response to a step at 0.5 s (tau 0.4): it starts moving at 0.5, settles into 2% at
    # 0.5 + tau*ln(50); it crosses 0.5 at 0.5 + tau*ln(2).
    t = np.linspace(0.0, 5.0, 50001)
    y = np.where(t > 0.5, 1 - np.exp(-(t - 0.5) / 0.4), 0.0)
    s = summarize(t, y, level=0.5)
    assert s["start_time"] == pytest.approx(0.5, abs=1e-4)
    assert s["settling_time"] == pytest.approx(0.4 * math.log(50), abs=5e-4)  # grid 1e-4
    assert s["crossing_time"] == pytest.approx(0.5 + 0.4 * math.log(2), abs=1e-6)
    assert "jumps" not in s
    assert summarize(t, y, level=2.0)["crossing_time"] is None
    # Two samples at one time are a jump; 12 of them: counted, the first 10 listed.
    times = np.repeat(np.arange(13.0), 2)[1:-1]
    values = np.repeat(np.arange(12.0), 2)
    j = summarize(times, values)
    assert j["jumps"] == 12 - 1 and j["jump_times"] == [float(k) for k in range(1, 11)]


def test_std_of_a_small_variation_on_a_large_offset():
    t = np.linspace(0.0, 2 * np.pi, 4001)
    s = summarize(t, 1e6 + np.sin(t))
    assert s["std"] == pytest.approx(1 / math.sqrt(2), rel=1e-4) and s["mean"] == pytest.approx(1e6, rel=1e-9)
