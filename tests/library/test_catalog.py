"""The catalog as a whole: every block builds from its metadata, simulates, and is documented.

Each block is built from its documented defaults and `example_args`, fed by
Constants (of the shape its PortDoc states, or from the small table below for
blocks that need particular inputs), and simulated for a short time inside a
diagram. To keep compile time down, the blocks of one category share one
diagram; when it fails, each block of the category is simulated alone to name
the culprits.
"""

from __future__ import annotations

import inspect
import re
import types

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.library import catalog, categories

T_END = 0.25
OPTIONS = jx.SimulatorOptions(max_minor_step_size=0.05)

# Inputs for blocks whose ports need particular shapes or values: {block: {port name: value}}.
INPUTS = {
    "CoordinateRotation": {"rotation": [1.0, 0.0, 0.0, 0.0]},
    "CoordinateRotationConversion": {"in_0": [1.0, 0.0, 0.0, 0.0]},
    "ForEach": {"in_0": [0.5, 1.0, 1.5]},
    "RigidBody": {"force": [0.0, 0.0, 1.0], "torque": [0.0, 0.0, 0.1]},
}


def _double_integrator():
    return jx.library.LTISystem([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1)))


def _reference_fmu(name: str) -> str:
    """A Modelica Reference FMU from ../shared (CI has it beside the checkout); skips without it."""
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "fmi" / "reference-fmus" / "fmi2"
    if not (path / f"{name}.fmu").exists():
        pytest.skip(f"the Reference FMU corpus is not at {path}")
    pytest.importorskip("fmpy", reason="FMU blocks need fmpy (pip install 'jaxonomy[fmi]')")
    return str(path / f"{name}.fmu")


def _nmpc_args():
    return dict(plant=_double_integrator(), Q=np.eye(2), QN=np.eye(2), R=np.eye(1), N=4, nh=1, dt=0.1)


# Constructor arguments for blocks that need Python objects (a plant, results, a file): {block: factory}.
ARGS = {
    "DataSource": lambda tmp: {"file_name": str(tmp / "data.csv")},
    "SimulationResultsSource": lambda tmp: {
        "results": types.SimpleNamespace(time=np.array([0.0, 1.0]), outputs={"y": np.array([0.0, 2.0])}),
        "signal_name": "y"},
    "DirectShootingNMPC": lambda tmp: _nmpc_args(),
    "DirectTranscriptionNMPC": lambda tmp: _nmpc_args(),
    "HermiteSimpsonNMPC": lambda tmp: {k: v for k, v in _nmpc_args().items() if k != "nh"},
    "FiniteHorizonLinearQuadraticRegulator": lambda tmp: dict(t0=0.0, tf=1.0, plant=_double_integrator(),
                                                              Qf=np.eye(2), func_Q=np.eye(2), func_R=np.eye(1)),
    "ModelicaFMU": lambda tmp: {"file_name": _reference_fmu("VanDerPol"), "dt": 0.05},
    "ModelicaFMUME": lambda tmp: {"file_name": _reference_fmu("BouncingBall")},
}
_EYE2 = [[2.0, 0.0], [0.0, 2.0]]
_PAIR = [0.5, 0.0]
INPUTS.update({
    "LinearQuadraticRegulator": {"in_0": _PAIR},
    "DiscreteTimeLinearQuadraticRegulator": {"in_0": _PAIR},
    "LinearDiscreteTimeMPC": {"x": _PAIR, "x_ref": [0.0, 0.0]},
    "LinearDiscreteTimeMPC_OSQP": {"x": _PAIR},
    "RecursiveLeastSquares": {"phi": _PAIR},
    "MatrixConcatenation": {"in_0": _EYE2, "in_1": _EYE2},
    "MatrixInversion": {"in_0": _EYE2},
    "MatrixMultiplication": {"in_0": _EYE2, "in_1": _EYE2},
    "Demultiplexer": {"in_0": _PAIR},
    "Demux": {"in_0": _PAIR},
    "Slice": {"in_0": _PAIR},
    "LookupTableND": {"in_0": _PAIR},
    "BusSelector": {"in_0": lambda: jx.library.bus_type(["a", "b"])(0.5, 1.0)},
    "BusUpdate": {"in_0": lambda: jx.library.bus_type(["a", "b"])(0.5, 1.0)},
    "BusMerge": {"in_0": lambda: jx.library.bus_type(["a"])(0.5), "in_1": lambda: jx.library.bus_type(["b"])(1.0)},
    "InterpolationUsingPrelookup": {"in_0": lambda: jx.library.PrelookupResult(jnp.asarray(1), jnp.asarray(0.25))},
})
INPUTS.update({name: {"x_0": [0.5, 0.0], "x_ref": [0.0, 0.0], "u_ref": [0.0]} for name in
               ("DirectShootingNMPC", "DirectTranscriptionNMPC", "HermiteSimpsonNMPC")})
INPUTS["FiniteHorizonLinearQuadraticRegulator"] = {"in_0": [0.5, 0.0]}
INPUTS.update({name: {"x": _PAIR, "u": [0.5]} for name in ("QuadraticCost", "IntegratedQuadraticCost")})


@pytest.fixture(scope="module", autouse=True)
def data_dir(tmp_path_factory):
    global DATA_DIR
    DATA_DIR = tmp_path_factory.mktemp("catalog")
    np.savetxt(DATA_DIR / "data.csv", np.array([[0.0, 1.0], [0.1, 2.0], [1.0, 3.0]]), delimiter=",")
    return DATA_DIR


DATA_DIR = None


def _block_names():
    return sorted(catalog())


def _shape(doc_shape: str):
    m = re.fullmatch(r"\(\s*((\d+\s*,\s*)*\d*)\s*,?\s*\)", doc_shape.strip())
    if not m:
        return None
    return tuple(int(p) for p in m.group(1).replace(" ", "").split(",") if p)


def _doc_for(info, port_name: str, direction: str):
    docs = info.inputs if direction == "in" else info.outputs
    for doc in docs:
        if doc.matches(port_name):
            return doc
        # Ports named by an argument (CustomJaxBlock's inputs, Expression's names): "{name}" is any name.
        if re.search(r"\{(?!i\})[^}]*\}", doc.name):
            pattern = "^" + re.sub(r"\\\{[^}]*\\\}", r"[A-Za-z_][A-Za-z0-9_]*", re.escape(doc.name)) + "$"
            if re.match(pattern, port_name):
                return doc
    return None


def build(name: str):
    info = catalog()[name]
    args = dict(info.example_args)
    if name in ARGS:
        args.update(ARGS[name](DATA_DIR))
    return info.cls(name=f"b_{name}", **args)


def _input_value(name: str, block, port):
    special = INPUTS.get(name, {})
    if port.name in special:
        value = special[port.name]
        return value() if callable(value) else jnp.asarray(value, float)
    doc = _doc_for(catalog()[name], port.name, "in")
    shape = _shape(doc.shape) if doc is not None else None
    return 0.5 * jnp.ones(shape or ())


class _Value(jx.LeafSystem):
    """A constant of any pytree (a bus, a PrelookupResult), which Constant would turn into an array."""

    def __init__(self, value, **kwargs):
        super().__init__(**kwargs)
        self.declare_output_port(lambda t, s, **p: value, requires_inputs=False)


def simulate_blocks(names):
    builder = jx.DiagramBuilder()
    recorded = {}
    for name in names:
        block = builder.add(build(name))
        for port in block.input_ports:
            src = builder.add(_Value(_input_value(name, block, port), name=f"in_{name}_{port.name}"))
            builder.connect(src.output_ports[0], port)
        for port in block.output_ports:
            recorded[f"{name}.{port.name}"] = port
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END), options=OPTIONS, recorded_signals=recorded)
    assert float(res.time[-1]) == pytest.approx(T_END) or res.stats.events > 0
    return res


@pytest.mark.parametrize("name", _block_names())
def test_block_is_documented_and_builds(name):
    info = catalog()[name]
    assert info.summary and info.description and info.example
    assert info.category in categories()
    signature = inspect.signature(info.cls.__init__)
    documented = {p.name for p in info.parameters}
    for pname, p in signature.parameters.items():
        if pname in ("self", "name", "ui_id") or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        assert pname in documented, f"{name}: parameter '{pname}' is not documented"
    for spec in info.parameters:
        assert spec.description.strip(), f"{name}: parameter '{spec.name}' has an empty description"
        if spec.required and name not in ARGS:
            assert spec.name in info.example_args, f"{name}: required '{spec.name}' is missing from example_args"
    block = build(name)
    for port in block.input_ports:
        assert _doc_for(info, port.name, "in") is not None, f"{name}: input '{port.name}' matches no PortDoc"
    for port in block.output_ports:
        assert _doc_for(info, port.name, "out") is not None, f"{name}: output '{port.name}' matches no PortDoc"


# "control" (the MPC and NMPC blocks, about 30 s) runs with the slow checks.
@pytest.mark.parametrize("category", [pytest.param(c, marks=pytest.mark.slow) if c == "control" else c
                                      for c in categories()])
def test_blocks_of_each_category_simulate(category):
    names = sorted(catalog(category))
    try:
        res = simulate_blocks(names)
    except Exception as exc:  # find out which blocks fail on their own
        failing = []
        for name in names:
            try:
                simulate_blocks([name])
            except Exception as single:  # noqa: BLE001 - reported below
                failing.append(f"{name}: {type(single).__name__}: {single}")
        detail = "\n".join(failing) or f"(no single block fails; together: {type(exc).__name__}: {exc})"
        pytest.fail(f"category '{category}':\n{detail}")
    for key, values in res.outputs.items():
        values = np.asarray(values)
        if values.dtype.kind == "f":
            assert np.all(np.isfinite(values)), f"{key} is not finite"


def test_the_library_has_at_least_150_blocks():
    classes = {info.cls for info in catalog().values()}
    assert len(classes) >= 150, f"the catalog lists {len(classes)} distinct blocks; the library promises 150+"
