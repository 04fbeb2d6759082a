"""Routing and bus blocks against NumPy; gradients through them; buses inside a simulation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError, ShapeError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import routing as R
from jaxonomy.library.math_ops import Gain
from jaxonomy.library.sources import Clock, Sine

RNG = np.random.default_rng(1)
V4 = RNG.normal(size=4)
V2 = RNG.normal(size=2)
M34 = RNG.normal(size=(3, 4))


def evaluate(block, *inputs, port=0):
    plan = get_plan(block)
    ctx = block.create_context()
    return plan.outputs(jnp.asarray(0.0), (ctx.state,), (dict(ctx.parameters),),
                        tuple(jax.tree_util.tree_map(jnp.asarray, u) for u in inputs), [(0, port)])[0]


CASES = [
    ("Mux", lambda: R.Mux(3), (V4, 2 * V4, -V4), [lambda a, b, c: np.stack([a, b, c])]),
    ("Demux", lambda: R.Demux(3), (M34,), [lambda m: m[0], lambda m: m[1], lambda m: m[2]]),
    ("Demux_chunks", lambda: R.Demux(2), (V4,), [lambda v: v[:2], lambda v: v[2:]]),
    ("Multiplexer", lambda: R.Multiplexer(3), (1.5, V2, V4), [lambda a, b, c: np.hstack([a, b, c])]),
    ("Demultiplexer", lambda: R.Demultiplexer(4), (V4,), [lambda v, k=k: v[k] for k in range(4)]),
    ("Demultiplexer_matrix", lambda: R.Demultiplexer(2), (M34,), [lambda m: m.ravel()[:6], lambda m: m.ravel()[6:]]),
    ("Slice", lambda: R.Slice("1:3"), (V4,), [lambda v: v[1:3]]),
    ("Slice_2d", lambda: R.Slice(":, 1"), (M34,), [lambda m: m[:, 1]]),
    ("Slice_step", lambda: R.Slice("::-2"), (V4,), [lambda v: v[::-2]]),
    ("Slice_index", lambda: R.Slice("2"), (V4,), [lambda v: v[2]]),
    ("Slice_ellipsis", lambda: R.Slice("..., None, 0"), (M34,), [lambda m: m[..., None, 0]]),
    ("IOPort", R.IOPort, (M34,), [lambda m: m]),
    ("BusPassthrough", R.BusPassthrough, (V4,), [lambda v: v]),
    ("Convert_float32", lambda: R.SignalDatatypeConversion("float32"), (V4,), [lambda v: v.astype(np.float32)]),
]


@pytest.mark.parametrize("label, make, inputs, refs", CASES, ids=[c[0] for c in CASES])
def test_outputs_match_numpy(label, make, inputs, refs):
    block = make()
    assert len(block.output_ports) == len(refs)
    for k, ref in enumerate(refs):
        got = np.asarray(evaluate(block, *inputs, port=k))
        want = ref(*[np.asarray(u) for u in inputs])
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)


def test_datatype_conversions():
    x = np.array([-1.7, 0.0, 0.4, 2.6])
    for dtype in ("int32", "int64", "bool", "float16", "complex128"):
        got = np.asarray(evaluate(R.SignalDatatypeConversion(dtype), x))
        np.testing.assert_array_equal(got, x.astype(dtype))
        assert got.dtype == np.dtype(dtype)
    assert evaluate(R.SignalDatatypeConversion(jnp.int8), x).dtype == jnp.int8


@pytest.mark.parametrize("label, make, inputs, refs", [c for c in CASES if "Convert" not in c[0]],
                         ids=[c[0] for c in CASES if "Convert" not in c[0]])
def test_gradients_flow_through_routing(label, make, inputs, refs):
    block = make()
    assert block.__block_info__.differentiable
    for port in range(len(block.output_ports)):
        for k in range(len(inputs)):
            def f(x, k=k, port=port):
                args = list(inputs)
                args[k] = x
                y = evaluate(block, *args, port=port)
                return jnp.sum(y * jnp.arange(1.0, 1.0 + jnp.size(y)).reshape(jnp.shape(y)))

            x0 = jnp.asarray(inputs[k], jnp.float64)
            g = np.asarray(jax.grad(f)(x0))
            fd = np.zeros(np.shape(x0))
            for idx in np.ndindex(np.shape(x0)):
                e = np.zeros(np.shape(x0))
                e[idx] = 1e-6
                fd[idx] = (f(x0 + e) - f(x0 - e)) / 2e-6
            np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-8)


def test_split_errors_name_the_block():
    with pytest.raises(ShapeError, match=r"Demux 'd': cannot split the input of shape \(4,\) into 3"):
        evaluate(R.Demux(3, name="d"), V4)
    with pytest.raises(ShapeError, match=r"Demultiplexer 'd': cannot split the vector of shape \(4,\) into 3"):
        evaluate(R.Demultiplexer(3, name="d"), V4)


def test_bus_helpers():
    Bus = R.bus_type(["x", "v"])
    assert R.bus_type("x, v") is Bus  # same names, same type
    bus = Bus(x=1.0, v=np.array([2.0, 3.0]))
    nested = R.bus_type(["state", "u"])(state=bus, u=4.0)
    flat = R.flatten_bus(nested)
    assert list(flat) == ["state.x", "state.v", "u"]
    back = R.unflatten_bus(flat)
    assert R.bus_fields(back) == ("state", "u") and R.bus_fields(back.state) == ("x", "v")
    np.testing.assert_array_equal(back.state.v, bus.v)
    assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure(nested)
    for spec in (Bus, bus, {"x": 0, "v": 0}, ["x", "v"], "x,v", R.BusCreator(["x", "v"])):
        assert R.bus_fields(spec) == ("x", "v")
    merged = R.merge_buses(bus, {"u": 5.0, "x": -1.0}, on_collision="last")
    assert R.bus_fields(merged) == ("x", "v", "u") and merged.x == -1.0
    assert R.merge_buses(bus, {"u": 5.0, "x": -1.0}, on_collision="first").x == 1.0
    with pytest.raises(ValueError, match=r"share the field\(s\) \['x'\]"):
        R.merge_buses(bus, {"x": 0.0})
    with pytest.raises(ValueError, match="identifiers"):
        R.bus_type(["ok", "not ok"])
    with pytest.raises(TypeError, match="cannot read bus fields"):
        R.bus_fields(3.0)


def test_buses_inside_a_simulation_and_gradient_through_a_bus():
    b = jx.DiagramBuilder()
    sine = b.add(Sine(amplitude=2.0, frequency=1.0, name="sine"))
    clock = b.add(Clock(name="clock"))
    gain = b.add(Gain(np.array([1.0, -1.0, 0.5]), name="gain"))
    make = b.add(R.BusCreator(["pos", "t"], field_units=["m", "s"], name="make"))
    extra = b.add(R.BusCreator("vec", field_shapes=[(3,)], name="extra"))
    update = b.add(R.BusUpdate(make, "pos", name="update"))
    merge = b.add(R.BusMerge(["pos", "t"], ["vec"], name="merge"))
    nest = b.add(R.BusCreator(["inner", "k"], name="nest"))
    pick = b.add(R.BusSelector(["inner.pos", "inner.t", "inner.vec", "k"], name="pick"))
    part = b.add(R.BusSelector("inner.vec", slice_idx="1:", bus_unit="m", name="part"))
    b.connect(sine.output_ports[0], make.input_ports[0])
    b.connect(clock.output_ports[0], make.input_ports[1])
    b.connect(sine.output_ports[0], gain.input_ports[0])
    b.connect(gain.output_ports[0], extra.input_ports[0])
    b.connect(make.output_ports[0], update.input_ports[0])
    b.connect(clock.output_ports[0], update.input_ports[1])  # pos := t
    b.connect(update.output_ports[0], merge.input_ports[0])
    b.connect(extra.output_ports[0], merge.input_ports[1])
    b.connect(merge.output_ports[0], nest.input_ports[0])
    b.connect(sine.output_ports[0], nest.input_ports[1])
    b.connect(nest.output_ports[0], pick.input_ports[0])
    b.connect(nest.output_ports[0], part.input_ports[0])
    diagram = b.build()
    rec = {f"p{k}": pick.output_ports[k] for k in range(4)}
    rec["part"] = part.output_ports[0]
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0), recorded_signals=rec,
                      options=jx.SimulatorOptions(max_minor_step_size=0.25))
    t = res.time
    s = 2.0 * np.sin(t)
    np.testing.assert_allclose(res.outputs["p0"], t, atol=1e-15)
    np.testing.assert_allclose(res.outputs["p1"], t, atol=1e-15)
    np.testing.assert_allclose(res.outputs["p2"], s[:, None] * np.array([1.0, -1.0, 0.5]), atol=1e-14)
    np.testing.assert_allclose(res.outputs["p3"], s, atol=1e-14)
    np.testing.assert_allclose(res.outputs["part"], s[:, None] * np.array([-1.0, 0.5]), atol=1e-14)
    assert make.output_ports[0].units == {"pos": "m", "t": "s"} and part.output_ports[0].units == "m"
    # Gradient of a selected field through creator -> merge -> selector.
    creator, merger, selector = R.BusCreator(["a", "b"]), R.BusMerge(["a", "b"], ["c"]), R.BusSelector("b", slice_idx=0)

    def f(x):
        bus = evaluate(creator, x[0], x[1:])
        bus = evaluate(merger, bus, R.bus_type(["c"])(c=x[0]))
        return evaluate(selector, bus) * x[0]

    x0 = jnp.array([1.5, 2.0, 3.0])
    np.testing.assert_allclose(jax.grad(f)(x0), [2.0, 1.5, 0.0])


def test_bus_runtime_errors_name_block_and_field():
    with pytest.raises(ShapeError, match=r"BusSelector 's': the bus has no field 'z'; its fields are \['a', 'b'\]"):
        evaluate(R.BusSelector("z", name="s"), R.bus_type("a, b")(1.0, 2.0))
    with pytest.raises(ShapeError, match=r"BusCreator 'c': field 'a' expects shape \(2,\)"):
        evaluate(R.BusCreator(["a"], field_shapes=[(2,)], name="c"), V4)


@pytest.mark.parametrize("make, needle", [
    (lambda: R.Mux(0, name="m"), "Mux 'm': n_inputs=0"),
    (lambda: R.Demux(1.5, name="d"), "Demux 'd': n_outputs=1.5"),
    (lambda: R.Multiplexer(-1, name="m"), "Multiplexer 'm': n_in=-1"),
    (lambda: R.Demultiplexer(0, name="d"), "Demultiplexer 'd': n_out=0"),
    (lambda: R.Slice("1:2:3:4", name="s"), "Slice 's': slice_='1:2:3:4'"),
    (lambda: R.Slice("a", name="s"), "Slice 's': slice_='a'"),
    (lambda: R.Slice(3, name="s"), "Slice 's': slice_=3"),
    (lambda: R.SignalDatatypeConversion("float128x", name="c"), "SignalDatatypeConversion 'c': convert_to_type="),
    (lambda: R.BusCreator(["a", "a"], name="b"), "BusCreator 'b': field_names=['a', 'a']"),
    (lambda: R.BusCreator(["a b"], name="b"), "BusCreator 'b': field_names=['a b']"),
    (lambda: R.BusCreator([], name="b"), "BusCreator 'b': field_names is empty"),
    (lambda: R.BusCreator(["a"], field_units=["m", "s"], name="b"), "BusCreator 'b': field_units has 2 entries"),
    (lambda: R.BusCreator(["a"], field_shapes=[("x",)], name="b"), "BusCreator 'b': field_shapes=[('x',)]"),
    (lambda: R.BusSelector("a..b", name="s"), "BusSelector 's': field_name='a..b'"),
    (lambda: R.BusSelector("a", slice_idx="x:y", name="s"), "BusSelector 's': slice_idx='x:y'"),
    (lambda: R.BusUpdate(["a"], "b", name="u"), "BusUpdate 'u': field_name='b' is not a field"),
    (lambda: R.BusUpdate(3.0, "b", name="u"), "BusUpdate 'u': bus_spec: cannot read bus fields"),
    (lambda: R.BusMerge(["a"], ["a"], name="m"), "BusMerge 'm': bus_spec_a and bus_spec_b share the field(s) ['a']"),
    (lambda: R.BusMerge(["a"], ["b"], on_collision="skip", name="m"), "BusMerge 'm': on_collision='skip'"),
])
def test_validation_messages_name_block_and_parameter(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("routing")
    names = [n for n in R.__all__ if hasattr(getattr(R, n), "__block_info__")]
    assert set(names) <= set(blocks)
    for name in names:
        info = blocks[name]
        info.cls(**info.example_args)
        eval(info.example, vars(R))


def test_helper_errors_say_what_to_write():
    from jaxonomy.library.routing import bus_type, parse_slice

    with pytest.raises(ValueError, match=r"parse_slice\('0:1:2:3'\): '0:1:2:3' has 3 colons; write start:stop:step"):
        parse_slice("0:1:2:3")
    with pytest.raises(ValueError, match=r"parse_slice\('a'\): 'a' is not an integer index"):
        parse_slice("a")
    with pytest.raises(ValueError, match=r"parse_slice\('1:b'\): '1:b' is not start:stop:step with integers"):
        parse_slice("1:b")
    with pytest.raises(ValueError, match=r"got \['_x'\]: rename them"):
        bus_type(["a", "_x"])
    with pytest.raises(ValueError, match=r"must be distinct; got \['a', 'a'\]: rename the repeated ones"):
        bus_type(["a", "a"])
    assert parse_slice("1:, ::2") == (slice(1, None), slice(None, None, 2))


def test_merge_buses_messages_name_the_function_and_the_fix():
    from jaxonomy.library.routing import bus_type, merge_buses

    a, b = bus_type(["x", "v"])(x=1.0, v=2.0), bus_type(["v", "u"])(v=3.0, u=4.0)
    with pytest.raises(ValueError, match=r"merge_buses: the buses share the field\(s\) \['v'\]; rename them or pass "
                                         r"on_collision='first' or 'last'"):
        merge_buses(a, b)
    with pytest.raises(ValueError, match=r"merge_buses: on_collision='both' is not one of \['error', 'first', 'last'\]"):
        merge_buses(a, b, on_collision="both")
    assert merge_buses(a, b, on_collision="last")._asdict() == {"x": 1.0, "v": 3.0, "u": 4.0}
