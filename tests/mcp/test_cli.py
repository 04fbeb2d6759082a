"""The `jaxonomy` command line: demo replays a transcript and writes plots; run simulates a model file."""

from __future__ import annotations

import json

from jaxonomy.cli import main
from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec


def test_demo_replays_a_transcript_and_writes_plots(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--transcript", "van_der_pol"]) == 0
    out = capsys.readouterr().out
    assert "Van der Pol" in out and "0 failed checks" in out and "vdp.out_0[0]: final=" in out
    plots = sorted(tmp_path.glob("*.png"))
    assert len(plots) == 2 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in plots)


def test_demo_names_the_bundled_transcripts_when_one_is_missing(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--transcript", "nope"]) == 2
    assert "pid_mass_spring_damper" in capsys.readouterr().err


def test_run_simulates_a_model_file(tmp_path, capsys):
    spec = ModelSpec(name="decay", stop_time=2.0, blocks=[
        BlockSpec(type="Constant", name="u", parameters={"value": 1.0}),
        BlockSpec(type="ExpressionODE", name="x", parameters={"states": ["x"], "equations": ["u - x"],
                                                               "inputs": ["u"]}),
    ], connections=[ConnectionSpec(source="u.0", target="x.u")])
    path = tmp_path / "model.json"
    path.write_text(spec.model_dump_json())
    plot = tmp_path / "plot.png"
    assert main(["run", str(path), "--plot", str(plot), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summaries = json.loads(lines[-1])
    assert abs(summaries["x.out_0"]["final"] - (1 - 0.1353352832)) < 1e-5
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_run_reports_problems(tmp_path, capsys):
    spec = ModelSpec(name="open", blocks=[BlockSpec(type="Gain", name="g", parameters={"gain": 2.0})])
    path = tmp_path / "model.json"
    path.write_text(spec.model_dump_json())
    assert main(["run", str(path)]) == 1
    assert "input 'g.in_0' is not connected" in capsys.readouterr().err
