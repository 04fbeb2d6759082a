"""A repeated plain `simulate` reuses the last call's converted inputs
(`simulator._LastHostCall`); anything that changed between the calls must be seen.

References are closed forms of dx/dt = -k x + u: x(t) = x0 e^{-kt} + u/k (1 - e^{-kt})."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.simulation.simulator import compile_count


class Decay(jx.LeafSystem):
    def __init__(self, k=1.0, x0=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_input_port("u")
        self.declare_continuous_state(default_value=jnp.array([x0]), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, u, k):
        return -k * state.continuous_state + u


def exact(t, k, x0=1.0, u=0.0):
    return x0 * np.exp(-k * t) + u / k * (1 - np.exp(-k * t))


OPTS = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)


def final(system, ctx, tf=1.0, options=OPTS, **kw):
    return float(jx.simulate(system, ctx, (0.0, tf), options=options, **kw).context.continuous_state[0])


@pytest.fixture
def block():
    blk = Decay(k=2.0)
    blk.input_ports[0].fix_value(0.0)
    return blk


def test_same_context_twice_gives_the_same_run_without_compiling(block):
    ctx = block.create_context()
    first = final(block, ctx)
    count = compile_count(block)
    assert final(block, ctx) == first
    assert compile_count(block) == count
    assert first == pytest.approx(exact(1.0, 2.0), rel=1e-9)


def test_parameter_written_into_the_context_is_seen(block):
    ctx = block.create_context()
    final(block, ctx)
    ctx.parameters["k"] = 3.0  # the README's in-place idiom: the same context object
    assert final(block, ctx) == pytest.approx(exact(1.0, 3.0), rel=1e-9)


def test_new_state_new_tf_and_other_options_are_seen(block):
    ctx = block.create_context()
    final(block, ctx)
    assert final(block, ctx.with_continuous_state(jnp.array([4.0]))) == pytest.approx(
        exact(1.0, 2.0, x0=4.0), rel=1e-9)
    assert final(block, ctx, tf=2.0) == pytest.approx(exact(2.0, 2.0), rel=1e-9)
    loose = jx.SimulatorOptions(rtol=1e-3, atol=1e-6)
    assert final(block, ctx, options=loose) == pytest.approx(exact(1.0, 2.0), rel=1e-3)
    # An equal but distinct options object is the same configuration.
    assert final(block, ctx, options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12)) == pytest.approx(
        exact(1.0, 2.0), rel=1e-9)


def test_fixed_input_changed_between_calls_is_seen(block):
    ctx = block.create_context()
    final(block, ctx)
    block.input_ports[0].fix_value(2.0)
    assert final(block, ctx) == pytest.approx(exact(1.0, 2.0, u=2.0), rel=1e-9)


def test_recorded_signals_changed_between_calls_are_seen(block):
    ctx = block.create_context()
    port = block.output_ports[0]
    assert jx.simulate(block, ctx, (0.0, 1.0), options=OPTS).outputs is None
    rec = {"x": port}
    res = jx.simulate(block, ctx, (0.0, 1.0), options=OPTS, recorded_signals=rec)
    assert set(res.outputs) == {"x"}
    np.testing.assert_allclose(res.outputs["x"][:, 0], exact(res.time, 2.0), rtol=1e-8)
    rec["y"] = port  # the same dict, grown
    res = jx.simulate(block, ctx, (0.0, 1.0), options=OPTS, recorded_signals=rec)
    assert set(res.outputs) == {"x", "y"}
    assert jx.simulate(block, ctx, (0.0, 1.0), options=OPTS).outputs is None


def test_a_diagram_context_reused_and_written_through(block):
    builder = jx.DiagramBuilder()
    src = builder.add(jx.library.Constant(1.0, name="src"))
    plant = builder.add(Decay(k=2.0, name="plant"))
    builder.connect(src.output_ports[0], plant.input_ports[0])
    diagram = builder.build()
    ctx = diagram.create_context()

    def run():
        res = jx.simulate(diagram, ctx, (0.0, 1.0), options=OPTS)
        return float(res.context[plant.system_id].continuous_state[0])

    assert run() == pytest.approx(exact(1.0, 2.0, u=1.0), rel=1e-9)
    assert run() == pytest.approx(exact(1.0, 2.0, u=1.0), rel=1e-9)
    ctx.parameters["src.value"] = 3.0
    assert run() == pytest.approx(exact(1.0, 2.0, u=3.0), rel=1e-9)
    ctx.parameters["plant.k"] = 0.5
    assert run() == pytest.approx(exact(1.0, 0.5, u=3.0), rel=1e-9)


def test_threads_simulating_a_new_structure_at_once_all_succeed():
    """Server workers may run the first simulate of one structure together: one
    sets up the program's output layout while the others wait. A smoke test: the
    race it guards against (a layout redone during another thread's trace, which
    unset the layout that trace read) failed a concurrent MCP test once in CI,
    but this test did not catch it on the old code in three tries."""
    import threading
    import time

    for attempt in range(3):
        blk = jx.Decay(k=1.0 + attempt, x0=1.0)
        barrier = threading.Barrier(8)
        finals, errors = [], []

        def run(k):
            try:
                ctx = blk.create_context().with_parameter("k", 1.0 + 0.1 * k)
                barrier.wait()
                time.sleep(0.015 * k)  # staggered: some layouts fall within others' traces
                finals.append((k, float(jx.simulate(blk, ctx, (0.0, 1.0)).context.continuous_state)))
            except Exception as exc:  # noqa: BLE001 - reported below
                errors.append(repr(exc))

        threads = [threading.Thread(target=run, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert errors == []
        for k, value in finals:
            assert value == pytest.approx(np.exp(-(1.0 + 0.1 * k)), rel=1e-5)
