"""The model spec: spec -> Diagram, Diagram -> spec, Python export, edits and validation."""

from __future__ import annotations

import json
import runpy

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.library import PID, Constant, Expression, ExpressionODE, Step, TransferFunction
from jaxonomy.models.build import ModelSpecError, build_diagram, find_output_port, normalize_spec
from jaxonomy.models.convert import diagram_to_spec
from jaxonomy.models.edit import add_block, connect, disconnect, remove_block, set_parameters
from jaxonomy.models.export import spec_to_python
from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec, PortExport, SubsystemSpec
from jaxonomy.models.validate import validate_spec


def _python_diagram():
    """Step -> (r - y) -> PID -> plant 1/(s^2+2s+1) -> y, with the error formed in a subsystem."""
    inner = jx.DiagramBuilder()
    err = inner.add(Expression(expression="r - y", inputs=["r", "y"], name="err"))
    inner.export_input(err.input_ports[0], name="r")
    inner.export_input(err.input_ports[1], name="y")
    inner.export_output(err.output_ports[0], name="e")
    error = inner.build(name="error")

    builder = jx.DiagramBuilder()
    step = builder.add(Step(end_value=1.0, step_time=0.5, name="step"))
    builder.add(error)
    pid = builder.add(PID(kp=4.0, ki=2.0, kd=0.5, n=50.0, name="pid"))
    plant = builder.add(TransferFunction(num=[1.0], den=[1.0, 2.0, 1.0], name="plant"))
    osc = builder.add(ExpressionODE(states=["x", "v"], equations=["v", "-k*x + u"], parameters={"k": 4.0},
                                    inputs=["u"], initial_state=[0.5, 0.0], name="osc"))
    builder.connect(step.output_ports[0], error.input_ports[0])
    builder.connect(plant.output_ports[0], error.input_ports[1])
    builder.connect(error.output_ports[0], pid.input_ports[0])
    builder.connect(pid.output_ports[0], plant.input_ports[0])
    builder.connect(plant.output_ports[0], osc.input_ports[0])
    return builder.build(name="loop")


def _final(diagram, refs, t_end=4.0):
    signals = {r: find_output_port(diagram, r) for r in refs}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, t_end), jx.SimulatorOptions(rtol=1e-9, atol=1e-11),
                      recorded_signals=signals)
    return {r: np.asarray(res.outputs[r][-1]) for r in refs}


REFS = ["plant.out_0", "osc.out_0", "error.e"]


def test_python_diagram_round_trips_through_json():
    diagram = _python_diagram()
    spec = diagram_to_spec(diagram, stop_time=4.0)
    again = ModelSpec.model_validate_json(spec.model_dump_json())
    assert again == spec
    rebuilt = build_diagram(again)
    assert diagram_to_spec(rebuilt, stop_time=4.0) == spec
    assert [b.name for b in spec.blocks] == ["step", "pid", "plant", "osc"]
    assert spec.subsystems[0].inputs == [PortExport(name="r", port="err.r"), PortExport(name="y", port="err.y")]
    assert spec.block("pid").parameters == {"kp": 4.0, "ki": 2.0, "kd": 0.5, "n": 50.0}
    want, got = _final(diagram, REFS), _final(rebuilt, REFS)
    for ref in REFS:
        np.testing.assert_allclose(got[ref], want[ref], rtol=1e-12)


def test_with_parameters_values_are_written_back():
    diagram = _python_diagram().with_parameters({"pid.kp": 7.0, "osc.k": 9.0})
    spec = diagram_to_spec(diagram)
    assert spec.block("pid").parameters["kp"] == 7.0
    assert spec.block("osc").parameters["parameters"] == {"k": 9.0}


def test_exported_python_script_rebuilds_the_same_model(tmp_path, capsys):
    spec = diagram_to_spec(_python_diagram(), stop_time=4.0)
    spec = spec.model_copy(update={"parameters": {"gain": 4.0},
                                   "blocks": [b if b.name != "pid" else b.model_copy(
                                       update={"parameters": {**b.parameters, "kp": "gain"}}) for b in spec.blocks]})
    path = tmp_path / "model.py"
    path.write_text(spec_to_python(spec))
    namespace = runpy.run_path(str(path), run_name="__main__")
    printed = capsys.readouterr().out
    assert "plant.out_0" in printed
    rebuilt = namespace["build"]()
    substituted = spec.model_copy(update={"parameters": {}, "blocks": [
        b if b.name != "pid" else b.model_copy(update={"parameters": {**b.parameters, "kp": 4.0}})
        for b in spec.blocks]})
    assert diagram_to_spec(rebuilt, stop_time=4.0) == substituted
    want, got = _final(build_diagram(spec), REFS), _final(rebuilt, REFS)
    for ref in REFS:
        np.testing.assert_allclose(got[ref], want[ref], rtol=1e-12)


def test_model_parameters_and_port_indices_resolve():
    spec = ModelSpec(name="m", parameters={"k": 3.0}, blocks=[
        BlockSpec(type="Constant", name="c", parameters={"value": "k"}),
        BlockSpec(type="Expression", name="f", parameters={"expression": "a*u", "parameters": {"a": "k"}}),
    ], connections=[ConnectionSpec(source="c.0", target="f.in_0")])
    assert normalize_spec(spec).connections == [ConnectionSpec(source="c.out_0", target="f.u")]
    diagram = build_diagram(spec)
    assert float(find_output_port(diagram, "f.out_0").eval(diagram.create_context())) == 9.0


@pytest.mark.parametrize("block, message", [
    (BlockSpec(type="Stepp", name="s"), "unknown block type 'Stepp'; closest: Step"),
    (BlockSpec(type="Step", name="s", parameters={"end_valu": 1.0}), "has no parameter 'end_valu' (did you mean "
                                                                     "end_value?)"),
    (BlockSpec(type="TransferFunction", name="tf", parameters={"num": [1.0]}), "required parameter(s) den missing"),
    (BlockSpec(type="Constant", name="c", parameters={"value": "missing"}), "'missing' is not a model-level"),
    (BlockSpec(type="TransferFunction", name="tf", parameters={"num": [1.0, 2.0, 3.0], "den": [1.0, 1.0]}),
     "improper"),
    (BlockSpec(type="ForEach", name="f", parameters={"n": 2}), "needs Python code"),
    (BlockSpec(type="ExpressionODE", name="o", parameters={"states": ["x"], "equations": ["__import__('os')"]}),
     "the function '__import__' is not allowed"),
])
def test_block_errors_name_the_fix(block, message):
    with pytest.raises(ModelSpecError) as info:
        build_diagram(ModelSpec(name="m", blocks=[block]))
    assert message in str(info.value)


def test_spec_schema_rejects_bad_names_and_values():
    with pytest.raises(ValueError, match="no '.'"):
        BlockSpec(type="Step", name="a.b")
    with pytest.raises(ValueError, match="used twice"):
        ModelSpec(name="m", blocks=[BlockSpec(type="Step", name="s"), BlockSpec(type="Clock", name="s")])
    with pytest.raises(ValueError, match="must look like 'block.port'"):
        ConnectionSpec(source="s", target="t.0")
    with pytest.raises(ValueError, match="not a finite number"):
        BlockSpec(type="Constant", name="c", parameters={"value": float("nan")})
    schema = ModelSpec.model_json_schema()
    assert "blocks" in schema["properties"] and json.dumps(schema)


def _base() -> ModelSpec:
    spec = ModelSpec(name="m")
    spec, _ = add_block(spec, "Step", "step", {"step_time": 0.0})
    spec, block = add_block(spec, "TransferFunction", "plant", {"num": [1.0], "den": [1.0, 1.0]})
    assert [p.name for p in block.input_ports] == ["in_0"]
    return spec


def test_edits_return_new_specs_and_leave_the_old_one_alone():
    spec = _base()
    before = spec.model_dump()
    wired, conn = connect(spec, "step.0", "plant.0")
    assert conn == ConnectionSpec(source="step.out_0", target="plant.in_0")
    assert spec.model_dump() == before and len(wired.connections) == 1
    with pytest.raises(ModelSpecError, match=r"already connected to 'step.out_0'; disconnect\('plant.in_0'\)"):
        connect(wired, "step.out_0", "plant.in_0")
    with pytest.raises(ModelSpecError, match="has no input port 'u'; it has inputs: in_0 \\(0\\)"):
        connect(wired, "step.out_0", "plant.u")
    with pytest.raises(ModelSpecError, match="is an input port, not an output"):
        connect(wired, "plant.in_0", "plant.in_0")
    with pytest.raises(ModelSpecError, match="no block named 'stpe' \\(did you mean step\\?\\)"):
        connect(wired, "stpe.out_0", "plant.in_0")
    unwired, removed = disconnect(wired, "plant.0")
    assert removed == conn and unwired.connections == []
    smaller, dropped = remove_block(wired, "step")
    assert dropped == [conn] and smaller.names() == ["plant"]
    changed, _ = set_parameters(wired, "step", {"end_value": 2.0})
    assert changed.block("step").parameters == {"step_time": 0.0, "end_value": 2.0}
    assert wired.block("step").parameters == {"step_time": 0.0}
    with pytest.raises(ModelSpecError, match="already has a block named 'plant'"):
        add_block(wired, "Step", "plant")


def test_set_parameters_reaches_expression_parameters():
    spec, _ = add_block(ModelSpec(name="m"), "ExpressionODE", "ode",
                        {"states": ["x"], "equations": ["-k*x"], "parameters": {"k": 1.0}})
    spec, block = set_parameters(spec, "ode", {"k": 2.5})
    assert spec.block("ode").parameters["parameters"] == {"k": 2.5}
    assert float(block.dynamic_parameters["k"]) == 2.5
    with pytest.raises(ModelSpecError, match="no parameter 'q'.*equation parameters k"):
        set_parameters(spec, "ode", {"q": 1.0})


def test_validate_reports_each_problem_with_a_fix():
    spec = _base()
    problems = validate_spec(spec)
    assert [(p.kind, p.block, p.port) for p in problems] == [("unconnected_input", "plant", "in_0")]
    assert "connect('step.out_0', 'plant.in_0')" in problems[0].fix
    assert validate_spec(connect(spec, "step.out_0", "plant.in_0")[0]) == []
    assert validate_spec(ModelSpec(name="m"))[0].kind == "empty"

    loop = ModelSpec(name="loop")
    loop, _ = add_block(loop, "Expression", "a", {"expression": "u + 1"})
    loop, _ = add_block(loop, "Expression", "b", {"expression": "2*u"})
    loop, _ = connect(loop, "a.out_0", "b.u")
    loop, _ = connect(loop, "b.out_0", "a.u")
    [problem] = validate_spec(loop)
    assert problem.kind == "algebraic_loop" and "Integrator" in problem.fix

    shapes = ModelSpec(name="shapes")
    shapes, _ = add_block(shapes, "Constant", "c", {"value": [1.0, 2.0]})
    shapes, _ = add_block(shapes, "TransferFunction", "tf", {"num": [1.0], "den": [1.0, 1.0]})
    shapes, _ = connect(shapes, "c.out_0", "tf.in_0")
    [problem] = validate_spec(shapes)
    assert problem.kind == "shape_mismatch" and problem.block == "tf"
