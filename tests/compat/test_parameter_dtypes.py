"""Jaxonomy 3.1 compatibility: parameter dtypes (API-GAPS.md section 5, first fact; section 4's
`with_parameter`).

The facts: a Python int given as a block parameter stays integer and a Python float is weakly
typed, so a block's output follows the signal's dtype (`Gain(2)` on int32 stays int32,
`Constant(3)` is int64). With them, what this project requires on top: a new value never
truncates (`Gain(2)` given 0.5 holds 0.5, under `with_parameter`, `jax.grad` and
`simulate_batch`), a program compiled for one dtype is not reused for another, and a new value
of the same dtype compiles nothing. References are closed forms: y = k u, and for an
integrator fed by k * c, x(T) = x0 + k c T with dx(T)/dk = c T.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy import library as lib
from jaxonomy.simulation.program import compile_count

I32 = jnp.array([1, 2, -3], dtype=jnp.int32)
F32 = jnp.array([1.5, -2.0, 0.25], dtype=jnp.float32)
F64 = jnp.array([1.5, -2.0, 0.25], dtype=jnp.float64)


def _eval(block, *inputs):
    for port, value in zip(block.input_ports, inputs):
        port.fix_value(value)
    return block.output_ports[0].eval(block.create_context())


# -- outputs follow the signal's dtype --------------------------------------------------

@pytest.mark.parametrize("make, signal, expected", [
    (lambda: lib.Gain(2), I32, np.int32),       # an int gain keeps an int32 signal int32
    (lambda: lib.Gain(2.0), F32, np.float32),   # a Python float is weak: float32 stays float32
    (lambda: lib.Gain(2), F32, np.float32),
    (lambda: lib.Gain(2), F64, np.float64),
    (lambda: lib.Offset(1), I32, np.int32),
    (lambda: lib.Offset(0.5), F32, np.float32),
    (lambda: lib.Power(2), I32, np.int32),
    (lambda: lib.Power(2.0), F32, np.float32),
])
def test_a_python_number_parameter_keeps_the_signal_dtype(make, signal, expected):
    block = make()
    y = _eval(block, signal)
    assert y.dtype == expected
    k = block.parameters[next(iter(block.dynamic_parameters))]
    if isinstance(block, lib.Power):
        reference = np.asarray(signal, dtype=np.float64) ** float(k)
    elif isinstance(block, lib.Offset):
        reference = np.asarray(signal, dtype=np.float64) + float(k)
    else:
        reference = np.asarray(signal, dtype=np.float64) * float(k)
    np.testing.assert_allclose(np.asarray(y, dtype=np.float64), reference, rtol=1e-6)


def test_two_signals_of_one_dtype_add_in_it():
    assert _eval(lib.Adder(2), F32, F32).dtype == np.float32
    assert _eval(lib.Adder(2), I32, I32).dtype == np.int32


def test_constant_keeps_an_integer_integer_and_a_float_float():
    block = lib.Constant(3)
    three = block.output_ports[0].eval(block.create_context())
    assert three.dtype == np.int64 and int(three) == 3
    block = lib.Constant(2.5)
    assert block.output_ports[0].eval(block.create_context()).dtype == np.float64


def test_python_numbers_are_weakly_typed_and_numpy_values_keep_their_dtype():
    params = lib.Gain(2.0).create_context().parameters
    assert params["gain"].weak_type and params["gain"].dtype == np.float64
    params = lib.Gain(2).create_context().parameters
    assert params["gain"].weak_type and params["gain"].dtype == np.int64
    # An explicit NumPy dtype is strong: float32 gain on a float64 signal promotes to float64,
    # on a float32 signal stays float32.
    assert _eval(lib.Gain(np.float32(2.0)), F64).dtype == np.float64
    assert _eval(lib.Gain(np.float32(2.0)), F32).dtype == np.float32


def test_an_integer_gain_in_a_simulated_diagram_gives_integer_outputs():
    builder = jx.DiagramBuilder()
    c = builder.add(lib.Constant(np.int32(3), name="c"))
    g = builder.add(lib.Gain(2, name="g"))
    builder.connect(c.output_ports[0], g.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0), recorded_signals={"y": g.output_ports[0]})
    y = np.asarray(res.outputs["y"])
    assert y.dtype == np.int32
    np.testing.assert_array_equal(y, 6)


# -- a new value promotes, never truncates ----------------------------------------------

def test_with_parameter_promotes_an_integer_parameter_to_float():
    block = lib.Gain(2)
    ctx = block.create_context()
    block.input_ports[0].fix_value(F64)
    half = ctx.with_parameter("gain", 0.5)
    assert half.parameters["gain"].dtype == np.float64 and float(half.parameters["gain"]) == 0.5
    np.testing.assert_allclose(block.output_ports[0].eval(half), 0.5 * np.asarray(F64))
    # A NumPy float and a float32 array promote too; an int stays an int.
    assert float(ctx.with_parameter("gain", np.float64(1.25)).parameters["gain"]) == 1.25
    assert ctx.with_parameter("gain", 7).parameters["gain"].dtype == np.int64
    # Nothing narrows: a float64 parameter given a NumPy float32 stays float64.
    wide = lib.Gain(2.0).create_context().with_parameter("gain", np.float32(0.1))
    assert wide.parameters["gain"].dtype == np.float64 and float(wide.parameters["gain"]) == float(np.float32(0.1))
    assert ctx.parameters["gain"].dtype == np.int64  # the old context is unchanged


def test_a_diagram_path_and_a_block_default_promote_too():
    builder = jx.DiagramBuilder()
    g = builder.add(lib.Gain(2, name="g"))
    diagram = builder.build()
    ctx = diagram.create_context().with_parameters({"g.gain": 0.5})
    assert float(ctx.parameters["g.gain"]) == 0.5
    g.dynamic_parameters["gain"].set(0.25)  # a new default for later contexts
    assert float(diagram.create_context().parameters["g.gain"]) == 0.25
    assert float(g.with_parameter("gain", 1.5).get_parameter("gain")) == 1.5


def test_a_parameter_object_set_to_a_float_promotes_the_block_parameter():
    k = jx.Parameter(2, name="k")
    block = lib.Gain(k)
    k.set(0.5)
    assert float(block.create_context().parameters["gain"]) == 0.5


def _integrated_gain(gain):
    """Constant(c) -> Gain(gain) -> Integrator(x0): x(T) = x0 + gain * c * T."""
    builder = jx.DiagramBuilder()
    c = builder.add(lib.Constant(1.5, name="c"))
    g = builder.add(lib.Gain(gain, name="g"))
    x = builder.add(lib.Integrator(0.25, name="x"))
    builder.connect(c.output_ports[0], g.input_ports[0])
    builder.connect(g.output_ports[0], x.input_ports[0])
    return builder.build(), x


def test_simulate_with_a_float_for_an_integer_gain_gives_the_float_answer():
    diagram, _ = _integrated_gain(2)
    ctx = diagram.create_context()
    end = jx.simulate(diagram, ctx, (0.0, 2.0)).context.continuous_state[0]
    np.testing.assert_allclose(end, 0.25 + 2 * 1.5 * 2.0, rtol=1e-9)
    # The program compiled for the integer gain is not reused as is for 0.5 (it would give 0).
    end = jx.simulate(diagram, ctx.with_parameter("g.gain", 0.5), (0.0, 2.0)).context.continuous_state[0]
    np.testing.assert_allclose(end, 0.25 + 0.5 * 1.5 * 2.0, rtol=1e-9)
    # Written into the context directly, as a NumPy float: also promoted.
    raw = diagram.create_context()
    raw.parameters["g.gain"] = np.array(0.75)
    end = jx.simulate(diagram, raw, (0.0, 2.0)).context.continuous_state[0]
    np.testing.assert_allclose(end, 0.25 + 0.75 * 1.5 * 2.0, rtol=1e-9)


def test_grad_with_respect_to_an_integer_declared_gain_is_the_float_derivative():
    diagram, _ = _integrated_gain(2)
    opts = jx.SimulatorOptions(enable_autodiff=True)

    def end(gain):
        ctx = diagram.create_context().with_parameter("g.gain", gain)
        return jx.simulate(diagram, ctx, (0.0, 2.0), options=opts).context.continuous_state[0]

    np.testing.assert_allclose(jax.grad(end)(2.0), 1.5 * 2.0, rtol=1e-9)
    np.testing.assert_allclose(jax.jit(jax.grad(end))(0.5), 1.5 * 2.0, rtol=1e-9)
    # Forward mode, and the derivative of a port value at a context.
    np.testing.assert_allclose(jax.jacfwd(end)(2.0), 1.5 * 2.0, rtol=1e-9)
    block = lib.Gain(2)
    block.input_ports[0].fix_value(F64)
    dy = jax.grad(lambda k: jnp.sum(block.output_ports[0].eval(block.create_context().with_parameter("gain", k))))
    np.testing.assert_allclose(dy(3.0), float(jnp.sum(F64)), rtol=1e-12)


@pytest.mark.parametrize("gains", [np.array([0.5, 1.5]), [0.5, 1.5], [2, 0.5]], ids=["array", "list", "mixed"])
def test_simulate_batch_over_floats_of_an_integer_declared_gain(gains):
    """A batch of floats for Gain(2) is promoted, as with_parameter promotes one value (it ran as
    [0, 1] when the batch was cast to the default's dtype)."""
    diagram, x = _integrated_gain(2)
    res = jx.simulate_batch(diagram, (0.0, 2.0), {"g.gain": gains}, recorded_signals={"x": x.output_ports[0]})
    final = np.asarray(res.outputs["x"])[:, -1]
    np.testing.assert_allclose(final, 0.25 + np.asarray(gains, dtype=float) * 1.5 * 2.0, rtol=1e-9)


def test_simulate_batch_keeps_a_float32_parameter_for_python_floats():
    """Python numbers are weakly typed: they do not widen a float32 parameter (NumPy float64 arrays do)."""
    from jaxonomy.simulation.batch import _member_dtype

    ref = jnp.float32(1.0)
    assert _member_dtype(ref, [0.5, 1.5]) == np.float32
    assert _member_dtype(ref, np.array([0.5, 1.5])) == np.float64
    assert _member_dtype(jnp.asarray(2), [1, 2]).kind == "i"


# -- structural identity: compiled once per dtype ---------------------------------------

def test_a_new_value_of_the_same_dtype_compiles_nothing_and_a_new_dtype_compiles_once():
    diagram, _ = _integrated_gain(2)
    ctx = diagram.create_context()
    jx.simulate(diagram, ctx, (0.0, 1.0))
    first = compile_count(diagram)
    for value in (3, 5, np.int64(4)):  # integers: the integer program
        end = jx.simulate(diagram, ctx.with_parameter("g.gain", value), (0.0, 1.0)).context.continuous_state[0]
        np.testing.assert_allclose(end, 0.25 + int(value) * 1.5, rtol=1e-9)
    assert compile_count(diagram) == first
    end = jx.simulate(diagram, ctx.with_parameter("g.gain", 0.5), (0.0, 1.0)).context.continuous_state[0]
    np.testing.assert_allclose(end, 0.25 + 0.5 * 1.5, rtol=1e-9)
    floats = compile_count(diagram)
    assert floats == first + 1
    for value in (1.5, np.float64(2.5), -0.25):  # floats: the float program, whichever kind of float
        end = jx.simulate(diagram, ctx.with_parameter("g.gain", value), (0.0, 1.0)).context.continuous_state[0]
        np.testing.assert_allclose(end, 0.25 + float(value) * 1.5, rtol=1e-9)
    assert compile_count(diagram) == floats


# -- time and continuous states stay float64 (an engine decision, docs/compat.md) ------

def test_an_integer_initial_state_gives_a_float64_continuous_state():
    block = lib.Integrator(1)
    ctx = block.create_context()
    assert ctx.continuous_state.dtype == np.float64
    block.input_ports[0].fix_value(1)
    res = jx.simulate(block, ctx, (0.0, 0.5))
    assert res.context.continuous_state.dtype == np.float64
    np.testing.assert_allclose(res.context.continuous_state, 1.5, rtol=1e-9)
    assert res.context.time.dtype == np.float64


NONLINEAR = {  # block, NumPy reference
    "Saturate": (lambda: lib.Saturate(upper_limit=1.0, lower_limit=-1.0), lambda u: np.clip(u, -1.0, 1.0)),
    "Saturate(limit=)": (lambda: lib.Saturate(limit=1.0), lambda u: np.clip(u, -1.0, 1.0)),
    "DeadZone": (lambda: lib.DeadZone(half_range=0.5), lambda u: np.where(np.abs(u) <= 0.5, 0.0, u)),
    "DeadZoneInverse": (lambda: lib.DeadZoneInverse(half_range=0.5), lambda u: u + np.sign(u) * 0.5),
    "Quantizer": (lambda: lib.Quantizer(interval=0.5), lambda u: 0.5 * np.round(u / 0.5)),
    "Rounding": (lambda: lib.Rounding(), np.round),
    "WrapToPi": (lambda: lib.WrapToPi(), lambda u: np.mod(u + np.pi, 2 * np.pi) - np.pi),
    "SoftSaturate": (lambda: lib.SoftSaturate(lower_limit=-1.0, upper_limit=1.0, sharpness=1e4),
                     lambda u: np.clip(u, -1.0, 1.0)),
}


@pytest.mark.parametrize("name", sorted(NONLINEAR))
def test_nonlinear_blocks_follow_a_float32_signal_and_float_an_integer_one(name):
    """Python-number parameters are weak, so a float32 signal stays float32 (3.1); an integer signal
    becomes the default float."""
    make, reference = NONLINEAR[name]
    for u, dtype in ((np.array([0.3, -2.0, 1.7, 0.8], np.float32), np.float32), (np.array([1, -3, 2, 0]), np.float64)):
        block = make()
        block.input_ports[0].fix_value(jnp.asarray(u))
        y = block.output_ports[0].eval(block.create_context())
        assert y.dtype == dtype, (name, u.dtype, y.dtype)
        np.testing.assert_allclose(np.asarray(y, float), reference(u.astype(float)), atol=2e-4)
