"""Over one MCP session, only structure changes compile: new parameter values, a parameter set for the
first time, a new initial state, other stop times, other recorded signals and sweeps of other sizes reuse
the programs, and `recompiled` says so (the engine's compile counter)."""

from __future__ import annotations

import anyio
import numpy as np
import pytest
from mcp import Client

from mcp_server import Limits, build_server, operations
from mcp_server.execution import Workers
from mcp_server.tools._common import simulate_request

PLANT = {"states": ["y"], "equations": ["(K*u - y)/tau"], "inputs": ["u"], "parameters": {"K": 1.0, "tau": 1.0}}


def test_only_structure_changes_compile():
    async def main():
        async with Client(build_server()) as client:
            async def call(tool, **arguments):
                r = await client.call_tool(tool, arguments)
                assert not r.is_error, r.content[0].text
                return r.structured_content

            mid = (await call("create_model", name="fo"))["model_id"]
            await call("add_block", model_id=mid, block_type="Step", name="u", parameters={"step_time": 0.5})
            await call("add_block", model_id=mid, block_type="ExpressionODE", name="plant", parameters=PLANT)
            await call("add_block", model_id=mid, block_type="DeadZone", name="dz")
            await call("connect", model_id=mid, source="u.0", target="plant.u")
            await call("connect", model_id=mid, source="plant.0", target="dz.0")
            flags = []

            async def simulate(**extra):
                out = await call("simulate", model_id=mid, signals=["plant.out_0", "dz.out_0"], plot=False, **extra)
                flags.append(out["recompiled"])
                return out

            first = await simulate()
            await call("set_parameters", model_id=mid, block="plant", parameters={"tau": 2.0})
            await simulate()
            await call("set_parameters", model_id=mid, block="plant", parameters={"initial_state": [0.4]})
            fresh_state = await simulate()
            await simulate(stop_time=35.0)  # another power-of-two bucket than 10 s
            await simulate(stop_time=0.7)
            await simulate(stop_time=600.0)
            await call("set_parameters", model_id=mid, block="dz", parameters={"half_range": 0.1})  # a default
            await simulate()
            # Other signals of the same model: every output is recorded, so the same program.
            out = await call("simulate", model_id=mid, signals=["dz"], plot=False)
            flags.append(out["recompiled"])
            assert flags == [True] + [False] * 7
            assert fresh_state["signals"]["plant.out_0"]["final"] != first["signals"]["plant.out_0"]["final"]
            # y' = (u - y)/2 from 0.4, u a unit step at 0.5: y(10) = 1 + (0.4 e^(-1/4) - 1) e^(-4.75).
            exact = 1 + (0.4 * np.exp(-0.25) - 1) * np.exp(-4.75)
            assert fresh_state["signals"]["plant.out_0"]["final"] == pytest.approx(exact, rel=1e-5)
            # A structure change compiles once, then its values are reused again.
            await call("add_block", model_id=mid, block_type="Gain", name="g", parameters={"gain": 2.0})
            await call("connect", model_id=mid, source="plant.0", target="g.0")
            await simulate()
            await call("set_parameters", model_id=mid, block="g", parameters={"gain": 3.0})
            await simulate()
            assert flags[8:] == [True, False]

    anyio.run(main)


def test_sweeps_of_other_sizes_reuse_one_program_in_the_worker():
    """The sweep tool's operation in the worker process the server uses: batches of 5, 7 and 3 values are
    padded to 8 and share one program (the engine's compile counter, read in that process)."""
    spec = {"name": "fo", "blocks": [
        {"type": "Step", "name": "u", "parameters": {"step_time": 0.5}},
        {"type": "ExpressionODE", "name": "plant", "parameters": PLANT}],
        "connections": [{"source": "u.0", "target": "plant.u"}]}
    limits = Limits()

    async def main():
        workers = Workers(limits)
        try:
            answers, counts = [], []
            for values in ([0.5, 1.0, 1.5, 2.0, 2.5], [0.4, 0.8, 1.2, 1.6, 2.0, 2.4, 2.8], [3.0, 4.0, 5.0]):
                request = simulate_request(limits, {"parameter": "plant.tau", "values": values,
                                                    "signals": ["plant.out_0"], "stop_time": 5.0})
                answers.append(await workers.run(operations.sweep_op, spec, request, what="sweep"))
                counts.append((await workers.run(operations.compilations))["programs"])
            return answers, counts
        finally:
            workers.close()

    answers, counts = anyio.run(main)
    assert counts[0] >= 1 and counts == [counts[0]] * 3  # the first sweep compiled, the others reused it
    t, y = answers[1]["time"], answers[1]["outputs"]["plant.out_0"]
    assert y.shape[0] == 7
    for k, tau in enumerate([0.4, 0.8, 1.2, 1.6, 2.0, 2.4, 2.8]):
        exact = np.where(t > 0.5, 1.0 - np.exp(-(t - 0.5) / tau), 0.0)
        np.testing.assert_allclose(np.ravel(y[k]), exact, atol=2e-3)


def test_compare_signals_and_honest_get_signal_statistics():
    """x' = -x from 1 against the exact exp(-t) given as data, and against a recorded copy of itself."""
    import numpy as np

    async def main():
        async with Client(build_server()) as client:
            async def call(tool, **arguments):
                r = await client.call_tool(tool, arguments)
                assert not r.is_error, r.content[0].text
                return r.structured_content

            mid = (await call("create_model", name="decay"))["model_id"]
            await call("add_block", model_id=mid, block_type="ExpressionODE", name="x",
                       parameters={"states": ["x"], "equations": ["-x"], "initial_state": [1.0]})
            await call("add_block", model_id=mid, block_type="Gain", name="g", parameters={"gain": 2.0})
            await call("connect", model_id=mid, source="x.0", target="g.0")
            run = (await call("simulate", model_id=mid, stop_time=5.0, plot=False))["run_id"]
            t = np.linspace(0, 5, 501)
            exact = await call("compare_signals", run_id=run, signal="x.out_0[0]",
                               data={"time": t.tolist(), "values": np.exp(-t).tolist()})
            double = await call("compare_signals", run_id=run, signal="g.out_0", reference="x.out_0")
            window = await call("get_signal", run_id=run, signal="x.out_0", t_start=1.0, t_end=3.0, max_points=5)
            bad = await client.call_tool("compare_signals", {"run_id": run, "signal": "g.out_0"})
            return exact, double, window, bad

    exact, double, window, bad = anyio.run(main)
    # The data is interpolated linearly between its samples 0.01 apart: error <= 0.01**2 / 8 * max|y''|.
    assert exact["rms_difference"] < 1e-5 and exact["max_abs_difference"] < 0.01**2 / 8 + 2e-6
    # 2x - x = x: rms of exp(-t) over [0, 5] is sqrt((1 - e^-10) / 10).
    assert double["rms_difference"] == pytest.approx(((1 - np.exp(-10)) / 10) ** 0.5, rel=1e-4)
    assert double["time_of_max_difference"] == 0.0
    assert window["points"] <= 5 < window["total_points"]
    # The window's statistics are over every sample: mean of exp(-t) on [1, 3] = (e^-1 - e^-3) / 2.
    assert window["statistics"]["mean"] == pytest.approx((np.exp(-1) - np.exp(-3)) / 2, rel=1e-4)
    assert bad.is_error and "give either reference=" in bad.content[0].text
