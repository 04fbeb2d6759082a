"""What answers contain: statistics over every sample (get_signal, compare_signals) checked against NumPy on
the full recorded samples, one name per signal across tools."""

from __future__ import annotations

import anyio
import numpy as np
import pytest
from mcp import Client

from mcp_server import Limits, build_server

SPEC = {"name": "pair", "stop_time": 10.0, "blocks": [
    {"type": "Sine", "name": "drive", "parameters": {"amplitude": 1.0, "frequency": 1.3}},
    {"type": "ExpressionODE", "name": "lag", "parameters": {"states": ["y"], "equations": ["(u - y)/0.4"],
                                                             "inputs": ["u"]}},
], "connections": [{"source": "drive.out_0", "target": "lag.u"}]}


def _time_rms(t, y):
    return float(np.sqrt(np.trapezoid(y * y, t) / (t[-1] - t[0])))


def test_statistics_and_comparisons_are_over_every_sample():
    async def main(client):
        r = await client.call_tool("import_model", {"spec": SPEC})
        mid = r.structured_content["model_id"]
        sim = (await client.call_tool("simulate", {"model_id": mid, "plot": False})).structured_content
        run = sim["run_id"]
        full = {}
        for name in ("drive.out_0", "lag.out_0"):
            full[name] = (await client.call_tool("get_signal", {"run_id": run, "signal": name,
                                                                "max_points": Limits().max_points})).structured_content
        few = (await client.call_tool("get_signal", {"run_id": run, "signal": "lag.out_0[0]", "max_points": 20,
                                                     "t_start": 2.0, "t_end": 8.0})).structured_content
        cmp = (await client.call_tool("compare_signals", {"run_id": run, "signal": "lag.out_0",
                                                          "reference": "drive.out_0"})).structured_content
        t = full["drive.out_0"]["time"]
        inline = (await client.call_tool("compare_signals", {
            "run_id": run, "signal": "lag.out_0", "data": {"time": [t[0], t[-1]], "values": [0.0, 0.0]}}))
        return sim, full, few, cmp, inline.structured_content

    async def run():
        async with Client(build_server()) as client:
            return await main(client)

    sim, full, few, cmp, inline = anyio.run(run)
    assert full["lag.out_0"]["points"] == full["lag.out_0"]["total_points"] == sim["samples"]
    t = np.array(full["drive.out_0"]["time"])
    u = np.array(full["drive.out_0"]["values"])
    y = np.array(full["lag.out_0"]["values"])
    # one name: the summary's 'lag.out_0' (a one-state block), with or without [0]
    assert set(sim["signals"]) == {"drive.out_0", "lag.out_0"}
    assert sim["signals"]["lag.out_0"]["rms"] == pytest.approx(_time_rms(t, y), rel=1e-4)
    # 20 points returned, the statistics of all samples in [2, 8]
    w = (t >= 2.0) & (t <= 8.0)
    assert few["points"] <= 20 < few["total_points"] == int(w.sum())
    assert few["statistics"]["rms"] == pytest.approx(_time_rms(t[w], y[w]), rel=1e-4)
    assert few["statistics"]["max"] == pytest.approx(y[w].max(), rel=1e-5)
    d = y - u
    assert cmp["rms_difference"] == pytest.approx(_time_rms(t, d), rel=1e-4)
    assert cmp["max_abs_difference"] == pytest.approx(np.abs(d).max(), rel=1e-4)
    assert cmp["points"] == len(t)
    # against zeros given inline: the RMS of the signal itself
    assert inline["rms_difference"] == pytest.approx(_time_rms(t, y), rel=1e-3)


def test_one_name_per_signal_in_fit_sweep_linearize():
    """'lag.out_0' (as summaries name a one-state block) and 'lag.out_0[0]' are accepted everywhere."""

    async def main(client):
        mid = (await client.call_tool("import_model", {"spec": SPEC})).structured_content["model_id"]
        out = {}
        for name in ("lag.out_0", "lag.out_0[0]"):
            sweep = await client.call_tool("sweep", {"model_id": mid, "parameter": "drive.amplitude",
                                                     "values": [1.0, 2.0], "signals": [name]})
            lin = await client.call_tool("linearize", {"model_id": mid, "inputs": ["lag.u"], "outputs": [name]})
            out[name] = (sweep, lin)
        return out

    async def run():
        async with Client(build_server()) as client:
            return await main(client)

    for name, (sweep, lin) in anyio.run(run).items():
        assert not sweep.is_error, sweep.content[0].text
        assert not lin.is_error, lin.content[0].text
        (key,) = sweep.structured_content["table"]
        assert key == name and sweep.structured_content["table"][key]["max"][1] == pytest.approx(
            2 * sweep.structured_content["table"][key]["max"][0], rel=1e-4)  # solver tolerance
        assert lin.structured_content["A"] == [[-2.5]] and lin.structured_content["B"] == [[2.5]]


def test_simulate_gives_the_times_of_each_event_by_block():
    """The bouncing ball's bounce times from the engine's event log, against the closed form
    t_k = t_1 (1 + 2e + ... + 2e^(k-1)), t_1 = sqrt(2 h0 / g) (h0 = 5, g = 9.81, e = 0.8)."""
    spec = {"name": "ball", "stop_time": 8.0, "blocks": [{"type": "BouncingBall", "name": "ball"}]}

    async def main():
        async with Client(build_server()) as client:
            r = await client.call_tool("import_model", {"spec": spec})
            mid = r.structured_content["model_id"]
            sim = (await client.call_tool("simulate", {"model_id": mid, "plot": False})).structured_content
            return sim

    sim = anyio.run(main)
    times = sim["event_times"]["ball.bounce"]
    t1, e = np.sqrt(2 * 5.0 / 9.81), 0.8
    expected = [t1 * (1 + 2 * sum(e**j for j in range(1, k))) for k in range(1, 1 + sim["events"]["ball.bounce"])]
    expected = [t for t in expected if t <= 8.0][:10]
    assert len(times) == len(expected) >= 4
    np.testing.assert_allclose(times, expected, rtol=1e-5)  # answers carry 6 significant digits
