"""`load_model` / `load_model_from_dir`: a saved spec loads into a diagram that
simulates like the one it was saved from (an exponential decay, checked against
its closed form), and every bad input names what is wrong."""

from __future__ import annotations

import json

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.library import Gain, Integrator
from jaxonomy.models.build import ModelSpecError, find_output_port
from jaxonomy.models.convert import diagram_to_spec


def _decay_spec(k=0.7):
    """x' = -k x, x(0) = 2: an Integrator with a Gain in feedback."""
    builder = jx.DiagramBuilder()
    integ = builder.add(Integrator(initial_state=2.0, name="x"))
    gain = builder.add(Gain(-k, name="k"))
    builder.connect(integ.output_ports[0], gain.input_ports[0])
    builder.connect(gain.output_ports[0], integ.input_ports[0])
    return diagram_to_spec(builder.build(name="decay"), name="decay").model_dump(mode="json")


def _final_x(diagram, t_end=1.5):
    res = jx.simulate(diagram, diagram.create_context(), (0.0, t_end), jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"x": find_output_port(diagram, "x.out_0")})
    return float(np.asarray(res.outputs["x"])[-1])


@pytest.mark.parametrize("form", ["path", "text", "dict"])
def test_load_model_simulates_like_the_closed_form(tmp_path, form):
    spec = _decay_spec()
    path = tmp_path / "decay.json"
    path.write_text(json.dumps(spec))
    source = {"path": path, "text": json.dumps(spec), "dict": spec}[form]
    diagram = jx.load_model(str(source) if form == "path" else source)
    assert isinstance(diagram, jx.Diagram)
    assert _final_x(diagram) == pytest.approx(2.0 * np.exp(-0.7 * 1.5), rel=1e-8)


def test_load_model_from_dir_picks_model_json_or_the_only_json(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "model.json").write_text(json.dumps(_decay_spec(0.5)))
    (tmp_path / "a" / "other.json").write_text(json.dumps(_decay_spec(3.0)))
    assert _final_x(jx.load_model_from_dir(tmp_path / "a")) == pytest.approx(2.0 * np.exp(-0.75), rel=1e-8)
    assert _final_x(jx.load_model_from_dir(tmp_path / "a", "other.json")) == pytest.approx(2.0 * np.exp(-4.5), rel=1e-8)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "only.json").write_text(json.dumps(_decay_spec(1.0)))
    assert _final_x(jx.load_model_from_dir(tmp_path / "b")) == pytest.approx(2.0 * np.exp(-1.5), rel=1e-8)


def test_load_model_errors_name_the_problem(tmp_path):
    with pytest.raises(ModelSpecError, match="is not a file"):
        jx.load_model(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ModelSpecError, match="not valid JSON|not a valid model"):
        jx.load_model(bad)
    spec = _decay_spec()
    spec["blocks"][0]["type"] = "NoSuchBlock"
    with pytest.raises(ModelSpecError, match="will not simulate.*NoSuchBlock"):
        jx.load_model(spec)
    spec = _decay_spec()
    spec["connections"] = spec["connections"][:1]
    with pytest.raises(ModelSpecError, match="not connected|unconnected|is not driven"):
        jx.load_model(spec)
    with pytest.raises(ModelSpecError, match="is not a directory"):
        jx.load_model_from_dir(tmp_path / "nowhere")
    (tmp_path / "two").mkdir()
    for n in ("p.json", "q.json"):
        (tmp_path / "two" / n).write_text(json.dumps(_decay_spec()))
    with pytest.raises(ModelSpecError, match=r"several \.json files \(p.json, q.json\)"):
        jx.load_model_from_dir(tmp_path / "two")
