"""The uncertainty and sensitivity tools through the SDK's in-memory client, against closed forms."""

from __future__ import annotations

import json
import math

import anyio
import pytest
from mcp import Client

from mcp_server import build_server
from mcp_server.limits import Limits


async def _model(client, name: str, ode: dict) -> str:
    made = await client.call_tool("create_model", {"name": name})
    model_id = made.structured_content["model_id"]
    added = await client.call_tool("add_block", {"model_id": model_id, "block_type": "ExpressionODE", "name": "p",
                                                 "parameters": ode})
    assert not added.is_error, added.content[0].text
    return model_id


# x' = a + 2 b from x(0) = 0, so x(2) = 2 a + 4 b with a, b ~ U(0, 1): Var = 4/12 + 16/12, S_a = 0.2, S_b = 0.8;
# in the unit cube every elementary effect of a is 2 and of b is 4 (mu_star exact, sigma 0).
LINEAR = {"states": ["x"], "equations": ["a + 2*b"], "parameters": {"a": 0.5, "b": 0.5}}
UNIT = {"p.a": ["uniform", 0.0, 1.0], "p.b": ["uniform", 0.0, 1.0]}


def test_sobol_and_morris_of_a_linear_model_match_the_closed_form():
    async def run():
        async with Client(build_server()) as client:
            model_id = await _model(client, "linear", LINEAR)
            before = (await client.call_tool("get_model", {"model_id": model_id})).structured_content
            sobol = await client.call_tool("sensitivity", {"model_id": model_id, "parameters": UNIT,
                                                           "signal": "p.out_0", "n_samples": 256, "stop_time": 2.0})
            morris = await client.call_tool("sensitivity", {"model_id": model_id, "parameters": UNIT,
                                                            "signal": "p.out_0", "method": "morris",
                                                            "n_trajectories": 8, "stop_time": 2.0})
            after = (await client.call_tool("get_model", {"model_id": model_id})).structured_content
            return sobol, morris, before, after

    sobol, morris, before, after = anyio.run(run)
    assert not sobol.is_error, sobol.content[0].text
    text = sobol.content[0].text
    assert len(text.encode()) < 4096
    assert [c.type for c in sobol.content] == ["text", "image"]
    out = json.loads(text)
    assert out["n_runs"] == 256 * 4
    assert out["ranking"] == ["p.b", "p.a"]
    idx = out["indices"]
    assert idx["p.a"]["S1"] == pytest.approx(0.2, abs=0.03) and idx["p.a"]["ST"] == pytest.approx(0.2, abs=0.03)
    assert idx["p.b"]["S1"] == pytest.approx(0.8, abs=0.03) and idx["p.b"]["ST"] == pytest.approx(0.8, abs=0.03)
    lo, hi = idx["p.b"]["ST_ci"]
    assert lo <= 0.8 <= hi
    assert out["quantity_mean"] == pytest.approx(3.0, rel=1e-3)
    assert out["quantity_std"] == pytest.approx(math.sqrt(20 / 12), rel=0.03)

    assert not morris.is_error, morris.content[0].text
    m = json.loads(morris.content[0].text)
    assert m["n_runs"] == 8 * 3
    assert m["indices"]["p.a"]["mu_star"] == pytest.approx(2.0, rel=1e-4)
    assert m["indices"]["p.b"]["mu_star"] == pytest.approx(4.0, rel=1e-4)
    assert m["indices"]["p.b"]["sigma"] == pytest.approx(0.0, abs=1e-4)
    assert before == after  # read-only tools


@pytest.mark.slow
def test_uncertainty_of_exponential_decay_matches_the_closed_form():
    """x' = -k x, x(0) = 1, k ~ U(0.5, 1.5): E x(T) = (e^{-T/2} - e^{-3T/2}) / T and
    E x(T)^2 = (e^{-T} - e^{-3T}) / (2 T)."""
    decay = {"states": ["x"], "equations": ["-k*x"], "parameters": {"k": 1.0}, "initial_state": [1.0]}

    async def run():
        async with Client(build_server()) as client:
            model_id = await _model(client, "decay", decay)
            return await client.call_tool("uncertainty", {"model_id": model_id, "parameters": {
                "p.k": ["uniform", 0.5, 1.5]}, "signals": ["p.out_0"], "n_samples": 512, "stop_time": 2.0})

    result = anyio.run(run)
    assert not result.is_error, result.content[0].text
    assert len(result.content[0].text.encode()) < 4096
    assert result.content[1].type == "image"
    out = json.loads(result.content[0].text)
    assert out["n_samples"] == 512 and out["n_failed"] == 0 and out["failures"] == {}
    t = 2.0
    mean = (math.exp(-t / 2) - math.exp(-3 * t / 2)) / t
    std = math.sqrt((math.exp(-t) - math.exp(-3 * t)) / (2 * t) - mean ** 2)
    final = out["signals"]["p.out_0"]["final"]
    assert final["mean"] == pytest.approx(mean, rel=1e-3)
    assert final["std"] == pytest.approx(std, rel=0.01)
    # quantiles of x(T) = exp(-k T) are exp(-T k_q) at the quantiles of k (monotone map)
    assert final["q50"] == pytest.approx(math.exp(-t * 1.0), rel=0.01)
    assert final["q05"] == pytest.approx(math.exp(-t * 1.45), rel=0.02)
    assert final["q95"] == pytest.approx(math.exp(-t * 0.55), rel=0.02)


@pytest.mark.slow
def test_failed_runs_are_reported_by_sample_index():
    """x' = c x^2 from x(0) = 1 is x(t) = 1 / (1 - c t): it blows up at t = 1/c, before stop_time = 1 for
    c > 1. Those runs are named by sample index, the others summarised."""
    blowup = {"states": ["x"], "equations": ["c*x*x"], "parameters": {"c": 0.1}, "initial_state": [1.0]}

    async def run():
        async with Client(build_server()) as client:
            model_id = await _model(client, "blowup", blowup)
            return await client.call_tool("uncertainty", {"model_id": model_id, "parameters": {
                "p.c": ["uniform", 0.0, 2.0]}, "signals": ["p.out_0"], "n_samples": 16, "sampler": "iid",
                "stop_time": 1.0})

    result = anyio.run(run)
    assert not result.is_error, result.content[0].text
    out = json.loads(result.content[0].text)
    # x(t) = 1 / (1 - c t) is finite on [0, 1] only for c < 1
    from jaxonomy.uq import Uniform, sample_parameters

    c = sample_parameters({"p.c": Uniform(0.0, 2.0)}, 16, 0)["p.c"]
    assert not ((c > 0.95) & (c < 1.05)).any(), "no run should sit at the edge"
    diverging = sorted(int(i) for i in (c > 1.0).nonzero()[0])
    assert diverging, "the seed should give some diverging runs"
    assert out["n_failed"] == len(diverging)
    assert sorted(int(k) for k in out["failures"]) == diverging[:10]


def test_oversize_and_bad_requests_are_refused_and_leave_the_session_unchanged():
    limits = Limits(max_uq_runs=1000)

    async def run():
        async with Client(build_server(limits)) as client:
            model_id = await _model(client, "linear", LINEAR)
            before = (await client.call_tool("get_model", {"model_id": model_id})).structured_content
            calls = {
                "runs": ("sensitivity", {"parameters": UNIT, "signal": "p.out_0", "n_samples": 512}),
                "samples": ("uncertainty", {"parameters": UNIT, "signals": ["p.out_0"], "n_samples": 5000}),
                "dist": ("uncertainty", {"parameters": {"p.a": ["cauchy", 0, 1]}, "signals": ["p.out_0"]}),
                "args": ("uncertainty", {"parameters": {"p.a": ["uniform", 1.0]}, "signals": ["p.out_0"]}),
                "range": ("uncertainty", {"parameters": {"p.a": ["uniform", 2.0, 1.0]}, "signals": ["p.out_0"]}),
                "path": ("sensitivity", {"parameters": {"p.zz": ["normal", 0, 1]}, "signal": "p.out_0"}),
                "static": ("sensitivity", {"parameters": {"p.equations": ["normal", 0, 1]}, "signal": "p.out_0"}),
                "signal": ("uncertainty", {"parameters": UNIT, "signals": ["nope.out_0"]}),
                "stop": ("uncertainty", {"parameters": UNIT, "signals": ["p.out_0"], "stop_time": 1e9}),
                "none": ("sensitivity", {"parameters": {}, "signal": "p.out_0"}),
            }
            answers = {}
            for key, (tool, args) in calls.items():
                answers[key] = await client.call_tool(tool, {"model_id": model_id, **args})
            after = (await client.call_tool("get_model", {"model_id": model_id})).structured_content
            return answers, before, after

    answers, before, after = anyio.run(run)
    assert all(a.is_error for a in answers.values()), {k: a.content[0].text for k, a in answers.items()}
    text = {k: a.content[0].text for k, a in answers.items()}
    assert "2048 runs; the limit is 1000" in text["runs"]
    assert "n_samples=5000 is above the limit of 1000" in text["samples"]
    assert "parameters['p.a']: unknown distribution 'cauchy'" in text["dist"]
    assert "parameters['p.a']: uniform takes 2 numbers (low, high)" in text["args"]
    assert "parameters['p.a']: Uniform: high must be > low" in text["range"]
    assert "parameters['p.zz']" in text["path"]
    assert "parameters['p.equations'] is static" in text["static"]
    assert "nope" in text["signal"]
    assert "stop_time must be in (0, 1e+06]" in text["stop"]
    assert "at least one uncertain parameter" in text["none"]
    assert before == after


def _pid_overshoot_reference(m: float, c: float, k: float, grid) -> float:
    """Overshoot (percent) of the unit-step response of the PID loop of transcripts/uq_pid_overshoot.jsonl
    on `grid`, from its closed-loop transfer function (SciPy's tf2ss, the step response by eigenvectors)."""
    import numpy as np
    import scipy.signal as sig

    kp, ki, kd, n = 10.0, 5.0, 2.0, 100.0
    # C(s) = kp + ki/s + kd n s/(s + n) over P(s) = 1/(m s^2 + c s + k): T = C_num / (C_den (m s^2 + c s + k) + C_num)
    c_num = np.polyadd(np.polyadd(kp * np.array([1.0, n, 0.0]), ki * np.array([1.0, n])), kd * n * np.array([1.0, 0, 0]))
    c_den = np.array([1.0, n, 0.0])
    a, b, cc, d = sig.tf2ss(c_num, np.polyadd(np.polymul(c_den, [m, c, k]), c_num))
    lam, v = np.linalg.eig(a)
    w = np.linalg.solve(v, b[:, 0])
    y = (cc @ v) @ (w[:, None] * (np.expm1(np.outer(lam, grid)) / lam[:, None])) + d[0, 0]
    y = y.real.ravel()
    return float((y.max() - y[-1]) / y[-1] * 100.0)


@pytest.mark.slow
def test_pid_overshoot_indices_match_salib_on_scipy_step_responses():
    """The transcript's claim (mass, then stiffness, then damping) against SALib's Saltelli sampling and
    analysis of the closed-loop step responses, on the tool's time grid (201 points over 12 s)."""
    import pathlib

    import numpy as np
    from SALib.analyze import sobol as salib_analyze
    from SALib.sample import sobol as salib_sample

    from mcp_server.transcripts import load_transcript, replay

    grid = np.linspace(0.0, 12.0, 201)
    problem = {"num_vars": 3, "names": ["msd.m", "msd.c", "msd.k"],
               "bounds": [[0.8, 1.2], [0.4, 0.6], [1.6, 2.4]]}
    x = salib_sample.sample(problem, 1024, seed=1)
    y = np.array([_pid_overshoot_reference(*row, grid) for row in x])
    ref = salib_analyze.analyze(problem, y, seed=1)
    assert _pid_overshoot_reference(1.0, 0.5, 2.0, grid) == pytest.approx(25.3, abs=0.2)

    transcript = load_transcript(pathlib.Path(__file__).parents[2] / "transcripts" / "uq_pid_overshoot.jsonl")

    async def run():
        async with Client(build_server()) as client:
            return await replay(client.call_tool, transcript)

    outcomes = anyio.run(run)
    assert [o.failures for o in outcomes if o.failures] == []
    sobol = next(o.structured for o in outcomes if o.tool == "sensitivity" and o.structured["method"] == "sobol")
    for i, name in enumerate(problem["names"]):
        assert sobol["indices"][name]["S1"] == pytest.approx(ref["S1"][i], abs=0.05), name
        assert sobol["indices"][name]["ST"] == pytest.approx(ref["ST"][i], abs=0.03), name
    assert sobol["ranking"] == [problem["names"][i] for i in np.argsort(-ref["ST"])]
