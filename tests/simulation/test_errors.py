"""Every error a user can hit in the engine, with its message checked."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

import jaxonomy as jx
from jaxonomy.framework import errors


class Pass(jx.LeafSystem):
    """y = u (direct feedthrough)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u: u, requires_inputs=True)


class Integrator(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=0.0, ode=lambda t, s, u: u)
        self.declare_continuous_state_output()


class Source(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_output_port(lambda t, s: jnp.sin(t), requires_inputs=False)


def test_unconnected_input_names_block_and_port():
    builder = jx.DiagramBuilder()
    builder.add(Integrator(name="integ"))
    diagram = builder.build()
    with pytest.raises(errors.InputNotConnectedError, match=r"Integrator 'integ': input 0 \('in_0'\) is not connected"):
        jx.simulate(diagram, diagram.create_context(), (0.0, 1.0))


def test_algebraic_loop_names_every_block_and_port():
    builder = jx.DiagramBuilder()
    a, b = builder.add(Pass(name="a"), Pass(name="b"))
    builder.connect(a.output_ports[0], b.input_ports[0])
    builder.connect(b.output_ports[0], a.input_ports[0])
    diagram = builder.build()
    with pytest.raises(errors.AlgebraicLoopError, match="Algebraic loop detected") as info:
        diagram.create_context()
    msg = str(info.value)
    assert "a.out_0" in msg and "b.out_0" in msg and "blocks: a, b" in msg


def test_loop_through_a_state_is_not_algebraic():
    builder = jx.DiagramBuilder()
    p, i = builder.add(Pass(name="p"), Integrator(name="i"))
    builder.connect(i.output_ports[0], p.input_ports[0])
    builder.connect(p.output_ports[0], i.input_ports[0])
    diagram = builder.build()
    ctx = diagram.create_context().with_subcontext(i.system_id,
                                                   diagram.create_context()[i.system_id].with_continuous_state(1.0))
    res = jx.simulate(diagram, ctx, (0.0, 1.0))
    assert abs(float(res.context[i.system_id].continuous_state) - jnp.e) < 1e-5


def test_duplicate_names():
    builder = jx.DiagramBuilder()
    builder.add(Source(name="src"))
    with pytest.raises(errors.SystemNameNotUniqueError, match="System name src is not unique"):
        builder.add(Source(name="src"))


def test_builder_misuse():
    builder = jx.DiagramBuilder()
    s, p = builder.add(Source(name="s"), Pass(name="p"))
    with pytest.raises(errors.BuilderError, match="must be an output port"):
        builder.connect(p.input_ports[0], p.input_ports[0])
    other = Pass(name="other")
    with pytest.raises(errors.BuilderError, match="System other is not registered"):
        builder.connect(s.output_ports[0], other.input_ports[0])
    builder.connect(s.output_ports[0], p.input_ports[0])
    with pytest.raises(errors.BuilderError, match="already connected"):
        builder.connect(s.output_ports[0], p.input_ports[0])
    builder.build()
    with pytest.raises(errors.BuilderError, match="build has already been called"):
        builder.build()
    with pytest.raises(errors.EmptyDiagramError):
        jx.DiagramBuilder().build()
    with pytest.raises(IndexError, match="Pass 'p' has 1 output port"):
        p.output_ports[3]


def test_ode_with_wrong_shape():
    class Bad(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.zeros(3), ode=lambda t, s: jnp.zeros(2))

    blk = Bad(name="bad")
    with pytest.raises(errors.ShapeError, match=r"Bad 'bad': the ODE returned shape \(2,\).*\(3,\)"):
        jx.simulate(blk, blk.create_context(), (0.0, 1.0))


def test_nan_in_state_names_time_and_block():
    class Blowup(jx.LeafSystem):
        """x' = sqrt(1.5 - t): NaN once the solver steps past t = 1.5."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array([1.0]),
                                          ode=lambda t, s: jnp.sqrt(1.5 - t) * jnp.ones(1))

    builder = jx.DiagramBuilder()
    builder.add(Source(name="ok"))
    builder.add(Blowup(name="boom"))
    diagram = builder.build()
    with pytest.raises(errors.SimulationError, match=r"non-finite \(NaN or inf\) in the step from t=1\.\d+ to t=.* in Blowup 'boom';"):
        jx.simulate(diagram, diagram.create_context(), (0.0, 3.0))


def test_unknown_and_conflicting_options():
    with pytest.raises(errors.OptionsError, match="has no option 'rtoll'; did you mean 'rtol'"):
        jx.SimulatorOptions(rtoll=1e-3)
    with pytest.raises(errors.OptionsError, match="conflicts with enable_autodiff"):
        jx.SimulatorOptions(enable_autodiff=True, diff_mode="forward")
    with pytest.raises(errors.OptionsError, match="ode_solver_method='euler' is not known"):
        jx.SimulatorOptions(ode_solver_method="euler")
    with pytest.raises(errors.OptionsError, match="math_backend='numpy' is not available"):
        jx.SimulatorOptions(math_backend="numpy")


def test_step_budget_exhausted_raises():
    blk = Integrator(name="i")
    blk.input_ports[0].fix_value(1.0)
    opts = jx.SimulatorOptions(max_steps=5, max_minor_step_size=0.01)
    with pytest.raises(errors.StepBudgetExceededError, match=r"max_steps=5.*raise SimulatorOptions\(max_steps"):
        jx.simulate(blk, blk.create_context(), (0.0, 1.0), options=opts)


def test_step_budget_exhausted_under_jit_raises():
    blk = Integrator(name="i")
    blk.input_ports[0].fix_value(1.0)
    opts = jx.SimulatorOptions(max_steps=5, max_minor_step_size=0.01)

    @jax.jit
    def run(x0):
        ctx = blk.create_context().with_continuous_state(x0)
        return jx.simulate(blk, ctx, (0.0, 1.0), options=opts).context.continuous_state

    with pytest.raises(Exception, match="step budget ran out"):
        jax.block_until_ready(run(0.0))


def test_context_of_another_system_is_rejected():
    a, b = Source(name="a"), Source(name="b")
    with pytest.raises(errors.BuildError, match="the context belongs to 'a', not to 'b'"):
        jx.simulate(b, a.create_context(), (0.0, 1.0))


def test_unknown_parameter_path():
    builder = jx.DiagramBuilder()
    builder.add(Integrator(name="i"))
    diagram = builder.build()
    with pytest.raises(errors.ParameterError, match="has no child named 'nope'"):
        diagram.create_context().with_parameters({"nope.k": 1.0})


def test_wall_time_limit_stops_a_host_run():
    blk = Integrator(name="i")
    blk.input_ports[0].fix_value(1.0)
    # 200k fixed steps: several chunks, the limit is hit after the first.
    opts = jx.SimulatorOptions(ode_solver_method="rk4", max_minor_step_size=1e-5, wall_time_limit=1e-6)
    with pytest.raises(errors.SimulationError, match="wall-time limit of 1e-06 s was reached"):
        jx.simulate(blk, blk.create_context(), (0.0, 2.0), options=opts)


def test_recording_under_jit_fills_its_buffer_then_raises():
    """Inside `jit` the recording buffer has a fixed size: a run that fits returns
    every row (the staged rows included); one that does not raises, naming the fix."""
    blk = Integrator(name="i")
    blk.input_ports[0].fix_value(1.0)
    rec = {"x": blk.output_ports[0]}

    def run(rows):
        opts = jx.SimulatorOptions(max_minor_step_size=0.01, buffer_length=rows)

        @jax.jit
        def go(x0):
            ctx = blk.create_context().with_continuous_state(x0)
            res = jx.simulate(blk, ctx, (0.0, 1.0), options=opts, recorded_signals=rec)
            return res.time, res.outputs["x"], res.num_samples

        return go(0.0)

    time, x, n = run(400)
    n = int(n)
    assert 101 <= n <= 120  # steps of at most 0.01 from t = 0 to 1
    assert bool(jnp.all(jnp.diff(time[:n]) > 0)) and float(time[n - 1]) == pytest.approx(1.0)
    assert jnp.allclose(x[:n], time[:n])  # x = t
    with pytest.raises(Exception, match=r"recording buffer is full; raise SimulatorOptions\(buffer_length"):
        jax.block_until_ready(run(50))


def test_reverse_mode_without_enable_autodiff_names_the_option():
    blk = jx.library.Integrator(1.0, name="x")
    b = jx.DiagramBuilder()
    g, i = b.add(jx.library.Gain(-2.0, name="g")), b.add(blk)
    b.connect(i.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], i.input_ports[0])
    d = b.build()

    def final(k, options=None):
        ctx = d.create_context().with_parameters({"g.gain": k})
        return jx.simulate(d, ctx, (0.0, 1.0), options=options).context[i.system_id].continuous_state

    with pytest.raises(errors.OptionsError, match=r"Diagram 'root' is being differentiated in reverse mode .*"
                                                  r"pass options=SimulatorOptions\(enable_autodiff=True\)"):
        jax.grad(final)(-2.0)
    # Forward mode needs no option, and with the option reverse mode gives exp(k) (x' = k x, x(0) = 1).
    assert float(jax.jacfwd(final)(-2.0)) == pytest.approx(float(jnp.exp(-2.0)), rel=1e-5)
    grad = jax.grad(lambda k: final(k, jx.SimulatorOptions(enable_autodiff=True)))(-2.0)
    assert float(grad) == pytest.approx(float(jnp.exp(-2.0)), rel=1e-5)
