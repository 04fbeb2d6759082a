"""Every bundled transcript replays as scripted, in memory and over stdio through `jaxonomy-mcp`."""

from __future__ import annotations

import anyio
import pytest
from mcp import Client

from mcp_server import build_server
from mcp_server.files import ENV_DATA_DIRS
from mcp_server.transcripts import bundled_transcripts, load_transcript, replay

from .conftest import ROOT

# The FMU transcripts (fmu_*) load the Modelica Reference FMUs: the server's data directory is their folder
# (CI has ../shared beside the checkout); without it they are skipped.
FMU_DATA = ROOT.parent / "shared" / "fmi" / "reference-fmus" / "fmi2"
TRANSCRIPTS = [p for p in bundled_transcripts() if FMU_DATA.is_dir() or not p.stem.startswith("fmu_")]


@pytest.fixture(autouse=True)
def _reference_fmus(monkeypatch):
    if FMU_DATA.is_dir():
        monkeypatch.setenv(ENV_DATA_DIRS, str(FMU_DATA))


def _failures(outcomes) -> list[str]:
    return [f"step {o.index} {o.tool} ({o.note}): {'; '.join(o.failures)} | {o.text[:300]}"
            for o in outcomes if o.failures]


def test_there_are_at_least_ten_transcripts():
    names = {p.stem for p in TRANSCRIPTS}
    assert len(names) >= 10
    for required in ("pid_mass_spring_damper", "lqr_pendulum", "bouncing_ball", "fit_first_order",
                     "linearize_pendulum", "damping_sweep", "kalman_noisy_plant", "van_der_pol",
                     "recover_from_errors", "export_and_reimport"):
        assert required in names


SLOW_TRANSCRIPTS = {"uq_pid_overshoot"}  # 20+ s: three studies of a closed loop (tests/mcp/test_uq_tools.py: the tools)


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_TRANSCRIPTS else p
                                  for p in TRANSCRIPTS], ids=[p.stem for p in TRANSCRIPTS])
def test_transcript_in_memory(path):
    transcript = load_transcript(path)

    async def run():
        async with Client(build_server()) as client:
            return await replay(client.call_tool, transcript)

    outcomes = anyio.run(run)
    assert len(outcomes) == len(transcript.steps)
    assert _failures(outcomes) == []


STDIO_SAMPLE = ["pid_mass_spring_damper", "bouncing_ball", "recover_from_errors"]


def test_some_transcripts_over_stdio(stdio_params):
    """A real `jaxonomy-mcp` subprocess serves a sample of the transcripts in one session (all of them:
    the slow test below)."""

    async def run():
        failures = []
        async with Client(stdio_params, read_timeout_seconds=300) as client:
            for path in [p for p in TRANSCRIPTS if p.stem in STDIO_SAMPLE]:
                outcomes = await replay(client.call_tool, load_transcript(path))
                failures += [f"{path.stem}: {f}" for f in _failures(outcomes)]
        return failures

    assert anyio.run(run) == []


@pytest.mark.slow
def test_every_transcript_over_stdio(stdio_params):
    """One `jaxonomy-mcp` subprocess serves every transcript in turn (one session, so ids keep counting)."""

    async def run():
        failures = []
        async with Client(stdio_params, read_timeout_seconds=300) as client:
            for path in TRANSCRIPTS:
                outcomes = await replay(client.call_tool, load_transcript(path))
                failures += [f"{path.stem}: {f}" for f in _failures(outcomes)]
            tools = await client.list_tools()
        return failures, {t.name for t in tools.tools}

    failures, tools = anyio.run(run)
    assert failures == []
    assert {"simulate", "fit_parameters", "linearize", "sweep"} <= tools


CATALOG_TOOLS = {"list_blocks", "describe_block"}
CANONICAL = ["task_pid_step", "task_lqr_pendulum", "task_fit_first_order", "task_bouncing_ball",
             "task_damping_sweep", "task_kalman_filter"]


@pytest.mark.parametrize("name", CANONICAL)
def test_canonical_tasks_fit_their_budget(name):
    """Each canonical task in at most 6 calls after the catalog look-up, every answer at most 4 kB of text
    (checked as the transcript replays: each step carries a max_text_bytes expectation)."""
    transcript = load_transcript(ROOT / "transcripts" / f"{name}.jsonl")
    calls = [s for s in transcript.steps if s["tool"] not in CATALOG_TOOLS]
    assert len(calls) <= 6, f"{name}: {len(calls)} calls"
    for step in transcript.steps:
        limits = [e["max_text_bytes"] for e in step.get("expect", []) if "max_text_bytes" in e]
        assert limits and limits[0] <= 4096, f"{name}: {step['tool']} has no 4 kB check"
