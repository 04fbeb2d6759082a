"""`LeafSystem.declare_initial_state`: the engine applies a block's initial-state function at t0,
so a new parameter value given through the context starts the run from the state consistent with
it (host and traced `simulate`, the first segment of `simulate_segment`, each member of
`simulate_batch`), with one compile for every value and derivatives that see the dependence.
Each result against the closed form and against a fresh block built at that value."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import BuildError, ShapeError
from jaxonomy.framework.plan import get_plan
from jaxonomy.simulation.simulator import compile_count, simulate_segment

T_END = 1.5


class Settle(jx.LeafSystem):
    """x' = -a x, y' = -a y from x(0) = x0, y(0) = x0 / a: y(0) depends on the parameter a, as an
    algebraic variable would. `complete` keeps a hand-set x and makes y = x / a."""

    def __init__(self, a=2.0, x0=1.0, with_complete=True, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("a", a)
        self.declare_dynamic_parameter("x0", x0)
        self.declare_continuous_state(default_value=jnp.array([x0, x0 / a]),
                                      ode=lambda t, s, a, x0: -a * s.continuous_state)
        self.declare_continuous_state_output()

        def solve(time, state, a, x0):
            return state.with_continuous_state(jnp.stack([x0, x0 / a]))

        def complete(time, state, a, x0):
            x = state.continuous_state[0]
            return state.with_continuous_state(jnp.stack([x, x / a]))

        self.declare_initial_state(solve, complete if with_complete else None)


def _closed_form(a, x0, t):
    return np.array([x0, x0 / a]) * np.exp(-a * t)


OPTS = jx.SimulatorOptions(rtol=1e-12, atol=1e-14)


def _final(block, ctx, t_end=T_END, options=OPTS):
    return jx.simulate(block, ctx, (0.0, t_end), options=options).context.continuous_state


def _fresh_final(a, x0=1.0):
    block = Settle(a=a, x0=x0)
    return np.asarray(_final(block, block.create_context()))


def test_new_parameter_value_moves_the_initial_state_without_recompiling():
    block = Settle()
    ctx = block.create_context()
    np.testing.assert_allclose(_final(block, ctx), _closed_form(2.0, 1.0, T_END), rtol=1e-9)
    compiled = compile_count(block)
    for a in (0.5, 3.0, 1.25):
        got = np.asarray(_final(block, ctx.with_parameter("a", a)))
        np.testing.assert_allclose(got, _closed_form(a, 1.0, T_END), rtol=1e-9)
        np.testing.assert_allclose(got, _fresh_final(a), rtol=0, atol=1e-10)
    got = np.asarray(_final(block, ctx.with_parameter("x0", 4.0)))
    np.testing.assert_allclose(got, _closed_form(2.0, 4.0, T_END), rtol=1e-9)
    assert compile_count(block) == compiled  # one program for every value


def test_state_set_by_hand_is_completed_or_kept():
    block = Settle()
    ctx = block.create_context().with_parameter("a", 0.5)
    by_hand = ctx.with_continuous_state(jnp.array([3.0, 100.0]))
    # complete: x = 3 stays, y is made x / a = 6 (x0 is not used)
    np.testing.assert_allclose(_final(block, by_hand), _closed_form(0.5, 3.0, T_END), rtol=1e-9)
    kept = Settle(with_complete=False)
    kctx = kept.create_context().with_parameter("a", 0.5)
    np.testing.assert_allclose(_final(kept, kctx.with_continuous_state(jnp.array([3.0, 100.0]))),
                               np.array([3.0, 100.0]) * np.exp(-0.5 * T_END), rtol=1e-9)
    # the default values, given as a new array, count as the default: solved
    np.testing.assert_allclose(_final(kept, kctx.with_continuous_state(jnp.array([1.0, 0.5]))),
                               _closed_form(0.5, 1.0, T_END), rtol=1e-9)


def test_segments_solve_only_the_first():
    block = Settle()
    ctx = block.create_context().with_parameter("a", 0.5)
    first = simulate_segment(block, ctx, (0.0, 0.7), 0.0, options=OPTS)
    np.testing.assert_allclose(first.context.continuous_state, _closed_form(0.5, 1.0, 0.7), rtol=1e-9)
    second = simulate_segment(block, first.context, (0.7, T_END), 0.0, options=OPTS)
    np.testing.assert_allclose(second.context.continuous_state, _closed_form(0.5, 1.0, T_END), rtol=1e-9)
    # a continued segment from the default state (by value) keeps it: no re-solve after t0 = origin
    cont = simulate_segment(block, ctx, (0.7, T_END), 0.0, options=OPTS)
    np.testing.assert_allclose(cont.context.continuous_state,
                               np.array([1.0, 0.5]) * np.exp(-0.5 * (T_END - 0.7)), rtol=1e-9)


@pytest.mark.slow  # 12 s on 2 cores (jit, jvp and grad compiles); the acausal jvp check stays in the default run
def test_traced_simulate_and_derivatives_see_the_initial_state():
    block = Settle()
    ctx = block.create_context()

    def final_y(a, options=OPTS):
        return _final(block, ctx.with_parameter("a", a), options=options)[1]

    a, eps = 0.8, 1e-5
    assert float(jax.jit(final_y)(a)) == pytest.approx(_fresh_final(a)[1], abs=1e-10)
    fd = (_fresh_final(a + eps)[1] - _fresh_final(a - eps)[1]) / (2 * eps)
    analytic = -np.exp(-a * T_END) * (1 / a**2 + T_END / a)  # d/da (exp(-a t) / a)
    _, tangent = jax.jvp(final_y, (a,), (1.0,))
    assert float(tangent) == pytest.approx(fd, rel=1e-6)
    assert float(tangent) == pytest.approx(analytic, rel=1e-7)
    grad = float(jax.grad(lambda a: final_y(a, OPTS.replace(enable_autodiff=True)))(a))
    assert grad == pytest.approx(fd, rel=1e-6)
    assert grad == pytest.approx(analytic, rel=1e-7)


def test_vmap_over_the_parameter_solves_each_value():
    block = Settle()
    ctx = block.create_context()
    a = jnp.array([0.5, 1.0, 3.0])
    got = np.asarray(jax.vmap(lambda a: _final(block, ctx.with_parameter("a", a)))(a))
    for k, value in enumerate(np.asarray(a)):
        np.testing.assert_allclose(got[k], _fresh_final(float(value)), rtol=0, atol=1e-10)


def test_gradient_wrt_a_traced_state_keeps_it():
    """A traced state counts as set by hand: the derivative w.r.t. x(0) at its default value is e^{-a t}."""
    block = Settle(with_complete=False)
    ctx = block.create_context()

    def final_x(x):
        return _final(block, ctx.with_continuous_state(x))[0]

    g = jax.jacfwd(final_x)(jnp.array([1.0, 0.5]))
    np.testing.assert_allclose(g, [np.exp(-2.0 * T_END), 0.0], rtol=1e-8)


def test_simulate_batch_solves_each_member_like_a_fresh_block():
    builder = jx.DiagramBuilder()
    blk = builder.add(Settle(name="s"))
    diagram = builder.build()
    a = np.array([0.5, 1.0, 3.0])
    res = jx.simulate_batch(diagram, (0.0, T_END), param_batches={"s.a": a}, options=OPTS,
                            recorded_signals={"x": blk.output_ports[0]})
    final = np.asarray(res.final_states[0].continuous_state)
    out = np.asarray(res.outputs["x"])
    for k, value in enumerate(a):
        np.testing.assert_allclose(out[k, 0], [1.0, 1.0 / value], rtol=0, atol=1e-12)
        np.testing.assert_allclose(final[k], _fresh_final(float(value)), rtol=0, atol=1e-10)
    # batched initial states are set by hand: completed (x kept, y = x / a), each member as simulate
    # treats that state (member 1 equals the default by value: solved, here to the same state)
    x0 = np.array([[2.0, 0.0], [1.0, 0.5], [0.5, 0.0]])
    res = jx.simulate_batch(diagram, (0.0, T_END), param_batches={"s.a": a}, initial_states={"s": x0},
                            options=OPTS, recorded_signals={"x": blk.output_ports[0]})
    final = np.asarray(res.final_states[0].continuous_state)
    for k, value in enumerate(a):
        np.testing.assert_allclose(final[k], _closed_form(value, x0[k, 0], T_END), rtol=1e-9)
        ctx = blk.create_context().with_parameter("a", float(value)).with_continuous_state(jnp.asarray(x0[k]))
        np.testing.assert_allclose(final[k], _final(blk, ctx), rtol=0, atol=1e-10)


def test_a_model_without_the_declaration_is_untouched():
    class Plain(jx.LeafSystem):
        def __init__(self):
            super().__init__(name="plain")
            self.declare_dynamic_parameter("a", 1.0)
            self.declare_continuous_state(default_value=jnp.array([1.0]),
                                          ode=lambda t, s, a: -a * s.continuous_state)

    block = Plain()
    jx.simulate(block, block.create_context(), (0.0, 1.0))
    plan = get_plan(block)
    assert plan.initial_state_leaves == ()
    programs = [k for k in block._plan_cache if isinstance(k, tuple) and k[0] == "program"]
    assert len(programs) == 1 and len(programs[0]) == 6  # the key has no initial-state entry
    assert next(v for k, v in block._plan_cache.items() if k == programs[0]).given == ()


def test_errors_name_the_block():
    class Bad(jx.LeafSystem):
        def __init__(self, solve):
            super().__init__(name="bad")
            self.declare_continuous_state(default_value=jnp.array([1.0]), ode=lambda t, s: -s.continuous_state)
            self.declare_initial_state(solve)

    with pytest.raises(BuildError, match="'bad': declare_initial_state needs callables"):
        Bad(3.0)
    block = Bad(lambda time, state: jnp.array([2.0]))
    with pytest.raises(ShapeError, match="'bad': the initial-state function must return a LeafState"):
        jx.simulate(block, block.create_context(), (0.0, 1.0))
