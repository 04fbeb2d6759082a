"""New values never compile again; new structure does."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import jaxonomy as jx
from jaxonomy.simulation.simulator import compile_count


class Decay(jx.LeafSystem):
    def __init__(self, k=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_continuous_state(default_value=jnp.array([1.0]), ode=lambda t, s, k: -k * s.continuous_state)
        self.declare_continuous_state_output()


def _diagram():
    builder = jx.DiagramBuilder()
    blk = builder.add(Decay(name="d"))
    return builder.build(), blk


def test_new_values_do_not_recompile():
    diagram, blk = _diagram()
    rec = {"x": blk.output_ports[0]}
    base = diagram.create_context()
    jx.simulate(diagram, base, (0.0, 1.0), recorded_signals=rec)
    first = compile_count(diagram)
    assert first == 1  # one program: init and the first chunk
    runs = [
        (base.with_parameters({"d.k": 2.0}), (0.0, 1.0)),  # Python float
        (base.with_parameters({"d.k": jnp.asarray(3.0)}), (0.0, 1.0)),  # JAX array
        (base.with_parameters({"d.k": np.float32(0.5)}), (0.0, 1.0)),  # NumPy float32
        (base, (0.5, 4.0)),  # new t_span
        (base, (0, 2)),  # integers in t_span
        (base.with_subcontext(blk.system_id, base[blk.system_id].with_continuous_state(jnp.array([7.0]))), (0.0, 1.0)),
    ]
    for ctx, span in runs:
        res = jx.simulate(diagram, ctx, span, recorded_signals=rec)
    ctx = diagram.create_context()
    ctx[blk.system_id].parameters["k"] = 4  # an int, set in place
    res = jx.simulate(diagram, ctx, (0.0, 1.0), recorded_signals=rec)
    np.testing.assert_allclose(res.outputs["x"][-1], np.exp(-4.0), rtol=1e-5)
    view = diagram.with_parameters({"d.k": 5.0})  # a view shares the compiled programs
    res = jx.simulate(view, view.create_context(), (0.0, 1.0), recorded_signals=rec)
    np.testing.assert_allclose(res.outputs["x"][-1], np.exp(-5.0), rtol=1e-5)
    assert compile_count(diagram) == first


def test_new_structure_or_options_compile_once_each():
    diagram, blk = _diagram()
    ctx = diagram.create_context()
    jx.simulate(diagram, ctx, (0.0, 1.0))
    n0 = compile_count(diagram)
    jx.simulate(diagram, ctx, (0.0, 1.0), options=jx.SimulatorOptions(rtol=1e-9))
    n1 = compile_count(diagram)
    assert n1 == n0 + 1
    jx.simulate(diagram, ctx, (0.0, 1.0), options=jx.SimulatorOptions(rtol=1e-9))
    assert compile_count(diagram) == n1


def test_a_run_inside_jit_with_a_new_t_span_value_then_on_the_host():
    """t_span values are kept as device scalars between host runs; a value first
    seen inside the user's `jit` is staged there and must not be kept (a leaked
    tracer would break the later host run)."""
    import jax

    diagram, blk = _diagram()
    ctx = diagram.create_context()
    t_end = 1.2345678  # a value no other test uses

    def final(k):
        c = ctx.with_parameters({"d.k": k})
        return jx.simulate(diagram, c, (0.0, t_end)).context[blk.system_id].continuous_state[0]

    np.testing.assert_allclose(jax.jit(final)(2.0), np.exp(-2.0 * t_end), rtol=1e-5)
    res = jx.simulate(diagram, ctx, (0.0, t_end), recorded_signals={"x": blk.output_ports[0]})
    np.testing.assert_allclose(res.outputs["x"][-1], np.exp(-t_end), rtol=1e-5)


def test_staged_recording_keeps_every_row_across_stage_and_chunk_boundaries():
    """Rows are staged in small arrays and flushed to the buffers every few steps
    (and the host drains the buffers in chunks): a long recording with a small
    buffer must equal the one with a large buffer, row for row."""
    diagram, blk = _diagram()
    ctx = diagram.create_context()
    rec = {"x": blk.output_ports[0]}
    opts = dict(rtol=1e-10, atol=1e-12, max_minor_step_size=0.01)
    small = jx.simulate(diagram, ctx, (0.0, 5.0), recorded_signals=rec,
                        options=jx.SimulatorOptions(buffer_length=37, **opts))
    large = jx.simulate(diagram, ctx, (0.0, 5.0), recorded_signals=rec,
                        options=jx.SimulatorOptions(buffer_length=100_000, **opts))
    assert len(large.time) > 500
    np.testing.assert_array_equal(small.time, large.time)
    np.testing.assert_array_equal(small.outputs["x"], large.outputs["x"])
    assert np.all(np.diff(small.time) > 0)
    np.testing.assert_allclose(small.outputs["x"][:, 0], np.exp(-small.time), rtol=1e-8)
