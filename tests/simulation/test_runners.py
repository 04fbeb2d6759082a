"""Runners over `simulate`: stepping, solver settings, Jacobians, costs, sweeps, devices.

References: closed-form solutions, SciPy `solve_ivp` at rtol 1e-10, central
finite differences, and `simulate` / `simulate_batch` on the same problem.
"""

from __future__ import annotations

import os
import subprocess
import sys
import re
import textwrap
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx
from jaxonomy.framework.errors import OptionsError, ParameterError, SimulationError
from jaxonomy.library import Gain, Integrator
from jaxonomy.simulation.batch import simulate_batch
from jaxonomy.simulation.runners import (
    JacobianResult,
    ODESolver,
    ODESolverOptions,
    Simulator,
    estimate_max_major_steps,
    scalar_cost_simulate,
    simulate_jacfwd,
)
from jaxonomy.simulation.sweeps import simulate_distributed, simulate_static_sweep

TIGHT = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)


class Decay(jx.LeafSystem):
    """x' = -k x, x of shape (n,)."""

    def __init__(self, n: int = 1, k: float = 1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_continuous_state(default_value=jnp.ones(n), ode=lambda t, s, k: -k * s.continuous_state)
        self.declare_continuous_state_output()


class Ticker(jx.LeafSystem):
    """Discrete count d += 1 every `period` (from t0); continuous x' = d."""

    def __init__(self, period: float = 0.1, **kwargs):
        super().__init__(**kwargs)
        self.declare_discrete_state(default_value=jnp.array(0.0))
        self.declare_periodic_update(lambda t, s: s.discrete_state + 1.0, period=period, offset=0.0)
        self.declare_continuous_state(default_value=jnp.array(0.0), ode=lambda t, s: s.discrete_state)
        self.declare_continuous_state_output()


class Square(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u: jnp.sum(u * u))


def _decay_diagram(k: float = 0.5, x0: float = 2.0):
    b = jx.DiagramBuilder()
    x = b.add(Integrator(x0, name="x"))
    g = b.add(Gain(-k, name="g"))
    b.connect(x.output_ports[0], g.input_ports[0])
    b.connect(g.output_ports[0], x.input_ports[0])
    return b.build(), x


# -- estimate_max_major_steps ------------------------------------------------------------


def test_estimate_follows_the_period_rule_and_suffices_for_a_run():
    blk = Ticker(period=0.01)
    assert estimate_max_major_steps(blk, (0.0, 10.0)) == 2000
    assert estimate_max_major_steps(blk, (5.0, 10.0)) == 1000  # counted from t0
    assert estimate_max_major_steps(blk, (0.0, 10.0), safety_factor=3) == 3000
    assert estimate_max_major_steps(blk, (0.0, 0.5)) == 100  # the floor
    assert estimate_max_major_steps(Ticker(period=0.1), (0.0, 10.0), max_major_step_length=0.02) == 1000
    assert estimate_max_major_steps(Decay(), (0.0, 10.0)) == 200
    assert estimate_max_major_steps(Decay(), (0.0, 10.0), max_major_step_length=0.05) == 400
    # 1000 ticks in (0, 10): the budget covers them; half the ticks' worth does not.
    n = estimate_max_major_steps(blk, (0.0, 10.0))
    res = jx.simulate(blk, blk.create_context(), (0.0, 10.0), options=jx.SimulatorOptions(max_major_steps=n))
    assert res.stats.major_steps == 1000 and float(res.context.discrete_state) == 1000.0
    with pytest.raises(jx.framework.errors.StepBudgetExceededError, match="max_major_steps=500"):
        jx.simulate(blk, blk.create_context(), (0.0, 10.0), options=jx.SimulatorOptions(max_major_steps=500))


def test_estimate_errors_name_the_argument():
    with pytest.raises(OptionsError, match=r"needs tspan=\(t0, tf\)"):
        estimate_max_major_steps(Decay(), (1.0,))
    with pytest.raises(OptionsError, match="ends before it starts"):
        estimate_max_major_steps(Decay(), (2.0, 1.0))
    with pytest.raises(OptionsError, match="safety_factor must be at least 1"):
        estimate_max_major_steps(Decay(), (0.0, 1.0), safety_factor=0)
    with pytest.raises(OptionsError, match="max_major_step_length must be positive"):
        estimate_max_major_steps(Decay(), (0.0, 1.0), max_major_step_length=-1.0)


# -- Simulator ---------------------------------------------------------------------------


def test_segments_match_one_run_and_the_closed_form():
    diagram, x = _decay_diagram(k=0.5, x0=2.0)
    sim = Simulator(diagram, options=TIGHT, recorded_signals={"x": x.output_ports[0]})
    state = sim.advance_to(0.3, diagram.create_context())
    assert state.step_end_reason == "reached_tf" and float(state.context.time) == 0.3
    seg = state.results_data
    assert seg.time[0] == 0.0 and seg.time[-1] == pytest.approx(0.3)
    for t_prev, tf in ((0.3, 0.7), (0.7, 1.0), (1.0, 2.5)):
        state = sim.advance_to(tf, state.context)
        assert state.results_data.time[0] == t_prev and state.step_end_reason == "reached_tf"
    assert float(state.context.time) == 2.5
    assert state.results_data.time[0] == pytest.approx(1.0) and state.results_data.time[-1] == pytest.approx(2.5)
    np.testing.assert_allclose(state.results_data.outputs["x"], 2.0 * np.exp(-0.5 * state.results_data.time),
                               rtol=1e-8)
    final = float(state.context.continuous_state[0])
    one = jx.simulate(diagram, diagram.create_context(), (0.0, 2.5), options=TIGHT)
    assert final == pytest.approx(2.0 * np.exp(-1.25), rel=1e-9)
    assert final == pytest.approx(float(one.context.continuous_state[0]), rel=1e-9)
    # Advancing to the current time is a no-op; going back is an error.
    same = sim.advance_to(2.5, state.context)
    assert same.context is state.context and same.results_data is None
    with pytest.raises(SimulationError, match=r"tf=1 is before the context's time 2.5"):
        sim.advance_to(1.0, state.context)


def test_segments_on_the_ticks_of_a_periodic_update_match_the_closed_form():
    """d counts ticks at 0, 0.1, ...; x(1) = 0.1 * (1 + ... + 10) = 5.5, d(1) = 10 (no tick at tf)."""
    blk = Ticker(period=0.1)
    sim = Simulator(blk, ode_solver="rk4", options=jx.SimulatorOptions(max_minor_step_size=0.05))
    state = blk.create_context()
    for tf in (0.3, 0.6, 1.0):
        state = sim.advance_to(tf, state if tf == 0.3 else state.context)
    assert float(state.context.discrete_state) == 10.0
    assert float(state.context.continuous_state) == pytest.approx(5.5, rel=1e-12)
    one = jx.simulate(blk, blk.create_context(), (0.0, 1.0))
    assert float(one.context.continuous_state) == pytest.approx(5.5, rel=1e-12)


def test_segments_off_the_tick_grid_match_one_run():
    """Segments ending between ticks keep the ticks on start_time + k*period: the
    counter and the integral match one simulate over the whole span."""
    blk = Ticker(period=0.1)
    opts = jx.SimulatorOptions(ode_solver_method="rk4", max_minor_step_size=0.05)
    sim = Simulator(blk, options=opts)
    state = blk.create_context()
    for tf in (0.25, 0.33, 0.71, 1.0):
        state = sim.advance_to(tf, state if tf == 0.25 else state.context)
    assert float(state.context.discrete_state) == 10.0
    assert float(state.context.continuous_state) == pytest.approx(5.5, rel=1e-12)
    # A start time off the grid of the context shifts the ticks by the same amount.
    shifted = Simulator(blk, options=opts, start_time=0.05)
    s1 = shifted.advance_to(0.5, blk.create_context().with_time(0.05))
    s2 = shifted.advance_to(1.05, s1.context)
    one = jx.simulate(blk, blk.create_context().with_time(0.05), (0.05, 1.05), options=opts)
    assert float(s2.context.discrete_state) == float(one.context.discrete_state) == 10.0
    assert float(s2.context.continuous_state) == pytest.approx(float(one.context.continuous_state), rel=1e-12)


def test_an_update_that_fires_once_fires_in_the_first_segment_only():
    class Once(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_discrete_state(default_value=jnp.array(0.0))
            self.declare_periodic_update(lambda t, s: s.discrete_state + 1.0, period=np.inf, offset=0.0)
            self.declare_continuous_state(default_value=jnp.array(0.0), ode=lambda t, s: 1.0)

    blk = Once(name="once")
    sim = Simulator(blk)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        state = sim.advance_to(0.5, blk.create_context())
        state = sim.advance_to(1.0, state.context)
    assert float(state.context.discrete_state) == 1.0
    assert float(state.context.continuous_state) == pytest.approx(1.0, rel=1e-12)


def test_advance_to_under_jit():
    blk = Decay(n=2, k=0.5)
    sim = Simulator(blk, options=TIGHT)
    reasons = []

    @jax.jit
    def run(x0):
        state = sim.advance_to(1.0, blk.create_context().with_continuous_state(x0))
        reasons.append(state.step_end_reason)
        return state.context.continuous_state, state.context.time

    x, t = run(jnp.array([1.0, 2.0]))
    np.testing.assert_allclose(x, np.array([1.0, 2.0]) * np.exp(-0.5), rtol=1e-9)
    assert float(t) == 1.0 and reasons == [None]


def test_a_terminal_event_ends_the_segment_early():
    class Fall(jx.LeafSystem):
        """x' = -1 from 1, terminal at x = 0.25 (t = 0.75)."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array(1.0), ode=lambda t, s: -1.0)
            self.declare_zero_crossing(lambda t, s: s.continuous_state - 0.25, direction="positive_then_non_positive",
                                       terminal=True)

    blk = Fall()
    state = Simulator(blk, options=TIGHT).advance_to(2.0, blk.create_context())
    assert state.step_end_reason == "terminal_event"
    assert float(state.context.time) == pytest.approx(0.75, abs=1e-9)
    assert state.results_data is None


def test_solver_choice_and_option_errors():
    diagram, _ = _decay_diagram()
    assert Simulator(diagram, ode_solver="BDF").options.ode_solver_method == "BDF"
    solver = ODESolver(diagram, ODESolverOptions(method="bdf", rtol=1e-9, atol=1e-11, max_step_size=0.1))
    sim = Simulator(diagram, ode_solver=solver, options=jx.SimulatorOptions(max_major_steps=50))
    assert (sim.options.ode_solver_method, sim.options.rtol, sim.options.max_minor_step_size,
            sim.options.max_major_steps) == ("bdf", 1e-9, 0.1, 50)
    state = sim.advance_to(1.0, diagram.create_context())
    assert float(state.context.continuous_state[0]) == pytest.approx(2.0 * np.exp(-0.5), rel=1e-7)
    assert Simulator(diagram, options=jx.SimulatorOptions(return_context=False)).options.return_context
    with pytest.raises(OptionsError, match="ode_solver must be an ODESolver or a method name, got int"):
        Simulator(diagram, ode_solver=3)
    with pytest.raises(OptionsError, match="options must be SimulatorOptions, got dict"):
        Simulator(diagram, options={"rtol": 1e-3})
    with pytest.raises(OptionsError, match="ode_solver_method='euler' is not known"):
        Simulator(diagram, ode_solver="euler")


# -- ODESolverOptions / ODESolver -----------------------------------------------------------


def test_ode_solver_options_defaults_and_errors():
    opts = ODESolverOptions()
    assert (opts.method, opts.rtol, opts.atol, opts.min_step_size, opts.max_step_size) == ("dopri5", 1e-3, 1e-6,
                                                                                           None, None)
    with pytest.raises(OptionsError, match=r"ODESolverOptions: method='euler' is not known; use one of \["):
        ODESolverOptions(method="euler")
    with pytest.raises(OptionsError, match="ODESolverOptions: atol must be positive, got 0"):
        ODESolverOptions(atol=0.0)
    with pytest.raises(OptionsError, match="ODESolverOptions: max_step_size must be positive, got -1"):
        ODESolverOptions(max_step_size=-1.0)
    with pytest.raises(OptionsError, match="min_step_size=0.5 is larger than max_step_size=0.1"):
        ODESolverOptions(min_step_size=0.5, max_step_size=0.1)
    with pytest.raises(OptionsError, match="ODESolver: options must be ODESolverOptions, got SimulatorOptions"):
        ODESolver(Decay(), jx.SimulatorOptions())


class VanDerPol(jx.LeafSystem):
    def __init__(self, mu: float = 1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mu", mu)
        self.declare_continuous_state(default_value=jnp.array([2.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, t, s, mu):
        x, v = s.continuous_state
        return jnp.array([v, mu * (1 - x * x) * v - x])


@pytest.mark.parametrize("method, name", [("rk45", "dopri5"), ("stiff", "bdf")])
def test_ode_solver_integrates_like_solve_ivp(method, name):
    blk = VanDerPol()
    solver = ODESolver(blk, ODESolverOptions(method=method, rtol=1e-10, atol=1e-12))
    assert solver.method == method and solver.method_name == name
    res = solver.integrate(blk.create_context(), (0.0, 3.0), recorded_signals={"x": blk.output_ports[0]})
    ref = solve_ivp(lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], (0.0, 3.0), [2.0, 0.0], method="DOP853",
                    rtol=1e-10, atol=1e-12, dense_output=True)
    np.testing.assert_allclose(res.context.continuous_state, ref.y[:, -1], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(res.outputs["x"], ref.sol(res.time).T, rtol=1e-6, atol=1e-8)


# -- simulate_jacfwd ------------------------------------------------------------------------


def _decay_context_fn(blk):
    def context_fn(p):
        return blk.create_context().with_parameters({"k": p["k"]}).with_continuous_state(p["x0"])

    return context_fn


def test_jacfwd_matches_the_closed_form_and_finite_differences():
    """x(t) = x0 exp(-k t): dx/dk = -t x0 exp(-k t), dx/dx0 = exp(-k t) (a diagonal for a vector x0)."""
    blk, t = Decay(n=2), 1.5
    params = {"k": jnp.asarray(0.7), "x0": jnp.array([1.0, -2.0])}
    value, jac = simulate_jacfwd(blk, _decay_context_fn(blk), (0.0, t), params, options=TIGHT, return_value=True)
    e = np.exp(-0.7 * t)
    np.testing.assert_allclose(value, np.array([1.0, -2.0]) * e, rtol=1e-9)
    np.testing.assert_allclose(jac["k"], -t * np.array([1.0, -2.0]) * e, rtol=1e-7)
    np.testing.assert_allclose(jac["x0"], e * np.eye(2), rtol=1e-8)

    def final(k):
        ctx = blk.create_context().with_parameters({"k": k}).with_continuous_state(params["x0"])
        return np.asarray(jx.simulate(blk, ctx, (0.0, t), options=TIGHT).context.continuous_state)

    h = 1e-5
    np.testing.assert_allclose(jac["k"], (final(0.7 + h) - final(0.7 - h)) / (2 * h), rtol=1e-6)


def test_jacfwd_of_an_output_fn_over_recorded_signals():
    """y = x(1)^2 + sum of the recorded x, on the fixed grid of rk4 (h = 0.1); against central
    differences of the same discretisation and, loosely, the closed form."""
    diagram, x = _decay_diagram(k=0.5, x0=2.0)
    opts = jx.SimulatorOptions(ode_solver_method="rk4", max_minor_step_size=0.1)
    rec = {"x": x.output_ports[0]}

    def context_fn(k):
        return diagram.create_context().with_parameters({"g.gain": -k})

    def output_fn(res):
        valid = jnp.arange(res.time.shape[0]) < res.num_samples
        return res.context.continuous_state[0] ** 2 + jnp.sum(jnp.where(valid, res.outputs["x"], 0.0))

    out = simulate_jacfwd(diagram, context_fn, (0.0, 1.0), jnp.asarray(0.5), output_fn, options=opts,
                          recorded_signals=rec, output_from="results", return_value=True)
    assert isinstance(out, JacobianResult)

    def host(k):
        res = jx.simulate(diagram, context_fn(k), (0.0, 1.0), options=opts, recorded_signals=rec)
        return float(res.context.continuous_state[0]) ** 2 + float(np.sum(res.outputs["x"]))

    times = jx.simulate(diagram, context_fn(0.5), (0.0, 1.0), options=opts, recorded_signals=rec).time
    h = 1e-5
    assert float(out.value) == pytest.approx(host(0.5), rel=1e-12)
    assert float(out.jacobian) == pytest.approx((host(0.5 + h) - host(0.5 - h)) / (2 * h), rel=1e-7)
    closed = -2 * 4.0 * np.exp(-1.0) - np.sum(times * 2.0 * np.exp(-0.5 * times))
    assert float(out.jacobian) == pytest.approx(closed, rel=1e-4)


# -- scalar_cost_simulate -------------------------------------------------------------------


def test_default_cost_and_gradient_against_the_closed_form():
    """J = sum x(t)^2 = |x0|^2 exp(-2 k t); dJ/dk = -2 t J, dJ/dx0 = 2 x0 exp(-2 k t)."""
    blk, t = Decay(n=2), 1.2
    params = {"k": jnp.asarray(0.4), "x0": jnp.array([1.0, 3.0])}
    e2 = np.exp(-2 * 0.4 * t)
    cost, grad = scalar_cost_simulate(blk, _decay_context_fn(blk), (0.0, t), params, options=TIGHT, return_grad=True)
    assert float(cost) == pytest.approx(10.0 * e2, rel=1e-9)
    assert float(grad["k"]) == pytest.approx(-2 * t * 10.0 * e2, rel=1e-7)
    np.testing.assert_allclose(grad["x0"], 2 * np.array([1.0, 3.0]) * e2, rtol=1e-8)


def test_integral_cost_accumulated_by_an_integrator():
    """J(k) = int_0^T (x0 e^{-k t})^2 dt = x0^2 (1 - e^{-2kT}) / (2k)."""
    b = jx.DiagramBuilder()
    plant = b.add(Decay(name="plant"))
    sq = b.add(Square(name="sq"))
    acc = b.add(Integrator(0.0, name="acc"))
    b.connect(plant.output_ports[0], sq.input_ports[0])
    b.connect(sq.output_ports[0], acc.input_ports[0])
    diagram = b.build()
    x0, big_t = 1.5, 2.0

    def context_fn(k):
        ctx = diagram.create_context().with_parameters({"plant.k": k})
        return ctx.with_subcontext(plant.system_id, ctx[plant.system_id].with_continuous_state(jnp.array([x0])))

    def cost_fn(res):
        return res.context[acc.system_id].continuous_state

    def closed(k):
        return x0**2 * (1 - np.exp(-2 * k * big_t)) / (2 * k)

    k, h = 0.8, 1e-5
    cost, grad = scalar_cost_simulate(diagram, context_fn, (0.0, big_t), jnp.asarray(k), cost_fn, options=TIGHT,
                                      return_grad=True)
    assert float(cost) == pytest.approx(closed(k), rel=1e-9)
    fd = (closed(k + h) - closed(k - h)) / (2 * h)
    assert float(grad) == pytest.approx(fd, rel=1e-7)
    # Without return_grad: a plain (host) run; central differences of the simulation itself.
    sim_fd = (float(scalar_cost_simulate(diagram, context_fn, (0.0, big_t), k + h, cost_fn, options=TIGHT))
              - float(scalar_cost_simulate(diagram, context_fn, (0.0, big_t), k - h, cost_fn, options=TIGHT))) / (2 * h)
    assert float(grad) == pytest.approx(sim_fd, rel=1e-5)
    with pytest.raises(OptionsError, match=r"cost_fn must return a scalar, got shape \(1,\)"):
        scalar_cost_simulate(diagram, context_fn, (0.0, big_t), k,
                             lambda res: res.context[plant.system_id].continuous_state)


# -- simulate_static_sweep -------------------------------------------------------------------


def _sweep_factory(n, k):
    b = jx.DiagramBuilder()
    b.add(Decay(n=n, k=k, name="plant"))
    return b.build()


def _plant_output(diagram):
    return {"x": diagram["plant"].output_ports[0]}


def test_static_sweep_zip_and_product():
    runs = simulate_static_sweep(_sweep_factory, (0.0, 1.0), {"n": [1, 3], "k": [0.5, 2.0]}, TIGHT, _plant_output)
    assert [r.point for r in runs] == [{"n": 1, "k": 0.5}, {"n": 3, "k": 2.0}]
    for run in runs:
        x = run.results.outputs["x"]
        assert x.shape == (run.results.time.shape[0], run.point["n"])
        np.testing.assert_allclose(x[-1], np.full(run.point["n"], np.exp(-run.point["k"])), rtol=1e-9)
    runs = simulate_static_sweep(_sweep_factory, (0.0, 1.0), {"n": [1, 2], "k": [0.5, 2.0]}, TIGHT,
                                 _plant_output, mode="product")
    assert [(r.point["n"], r.point["k"]) for r in runs] == [(1, 0.5), (1, 2.0), (2, 0.5), (2, 2.0)]
    for run in runs:
        np.testing.assert_allclose(run.results.context.continuous_state[0], np.exp(-run.point["k"]), rtol=1e-9)


def test_static_sweep_errors():
    calls = []

    def factory(**point):
        calls.append(point)
        return _sweep_factory(**point)

    with pytest.raises(OptionsError, match="mode='grid' is not known; use 'zip' or 'product'"):
        simulate_static_sweep(factory, (0.0, 1.0), {"n": [1], "k": [1.0]}, None, _plant_output, mode="grid")
    with pytest.raises(ParameterError, match=r"mode='zip' needs lists of one length, got \{'n': 2, 'k': 1\}"):
        simulate_static_sweep(factory, (0.0, 1.0), {"n": [1, 2], "k": [1.0]}, None, _plant_output)
    with pytest.raises(ParameterError, match="static_param_grid must be a non-empty dict"):
        simulate_static_sweep(factory, (0.0, 1.0), {}, None, _plant_output)
    with pytest.raises(ParameterError, match=r"static_param_grid\['n'\] must be a list of values, got int"):
        simulate_static_sweep(factory, (0.0, 1.0), {"n": 3}, None, _plant_output)
    assert calls == []  # nothing built before the grid was checked


# -- simulate_distributed ------------------------------------------------------------------------


def _assert_same_batch(a, b):
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_allclose(a.outputs["x"], b.outputs["x"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.final_time, b.final_time)
    np.testing.assert_allclose(a.final_states[0].continuous_state, b.final_states[0].continuous_state, rtol=1e-12)
    np.testing.assert_array_equal(a.num_samples, b.num_samples)


def test_distributed_on_one_device_and_on_two_chunks_matches_simulate_batch():
    blk = Decay(n=2, name="d")
    b = jx.DiagramBuilder()
    b.add(blk)
    diagram = b.build()
    rec = {"x": blk.output_ports[0]}
    k = np.array([0.5, 1.0, 1.5, 2.0])
    ref = simulate_batch(diagram, (0.0, 1.0), {"d.k": k}, options=TIGHT, recorded_signals=rec)
    one = simulate_distributed(diagram, (0.0, 1.0), {"d.k": k}, TIGHT, rec)
    _assert_same_batch(one, ref)
    # Two chunks (threads) on the same device: the split, the common grid and the join.
    cpu = jax.devices()[0]
    x0 = np.arange(8.0).reshape(4, 2)
    ref = simulate_batch(diagram, (0.0, 1.0), {"d.k": k}, options=TIGHT, recorded_signals=rec, initial_states={"d": x0})
    two = simulate_distributed(diagram, (0.0, 1.0), {"d.k": k}, TIGHT, rec, devices=[cpu, cpu],
                               initial_states={"d": x0})
    _assert_same_batch(two, ref)
    np.testing.assert_allclose(two.final_states[0].continuous_state, x0 * np.exp(-k)[:, None], rtol=1e-9)
    with pytest.raises(ParameterError, match="the batch size N=3 is not divisible by the 2 devices"):
        simulate_distributed(diagram, (0.0, 1.0), {"d.k": k[:3]}, TIGHT, rec, devices=[cpu, cpu])
    with pytest.raises(SimulationError, match=r"in the chunk of members 2 to 3 on .*: simulate_batch: 1 of 2 runs "
                                              r"did not reach t_end \(member 1: step budget"):
        simulate_distributed(diagram, (0.0, 1.0), {"d.k": np.array([1.0, 1.0, 1.0, 5000.0])},
                             jx.SimulatorOptions(max_steps=300), rec, devices=[cpu, cpu])
    with pytest.raises(TypeError, match="simulate_distributed needs a Diagram, got Decay"):
        simulate_distributed(blk, (0.0, 1.0), {"d.k": k}, TIGHT, rec)
    with pytest.raises(ParameterError, match="devices is empty"):
        simulate_distributed(diagram, (0.0, 1.0), {"d.k": k}, TIGHT, rec, devices=[])
    with pytest.raises(ParameterError, match="leading batch sizes differ"):
        simulate_distributed(diagram, (0.0, 1.0), {"d.k": k}, TIGHT, rec, initial_states={"d": x0[:2]})


_TWO_DEVICES = textwrap.dedent("""
    import jax, numpy as np
    import jaxonomy as jx
    import jax.numpy as jnp
    from jaxonomy.simulation import sweeps
    from jaxonomy.simulation.batch import simulate_batch
    assert len(jax.devices()) == 2, jax.devices()

    class Decay(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_dynamic_parameter("k", 1.0)
            self.declare_continuous_state(default_value=jnp.ones(2), ode=lambda t, s, k: -k * s.continuous_state)
            self.declare_continuous_state_output()

    b = jx.DiagramBuilder()
    blk = b.add(Decay(name="d"))
    diagram = b.build()
    rec = {"x": blk.output_ports[0]}
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
    k = np.array([0.5, 1.0, 1.5, 2.0])
    placed = []
    def spy(*args, **kwargs):
        out = simulate_batch(*args, **kwargs)
        placed.append({d.id for d in out.final_states[0].continuous_state.devices()})
        return out
    sweeps.simulate_batch = spy
    dist = sweeps.simulate_distributed(diagram, (0.0, 1.0), {"d.k": k}, opts, rec)
    ref = simulate_batch(diagram, (0.0, 1.0), {"d.k": k}, options=opts, recorded_signals=rec)
    assert sorted(map(sorted, placed)) == [[0], [1]], placed
    np.testing.assert_array_equal(dist.time, ref.time)
    np.testing.assert_allclose(dist.outputs["x"], ref.outputs["x"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(dist.final_states[0].continuous_state, np.exp(-k)[:, None] * np.ones(2), rtol=1e-9)
    print("OK")
""")


def test_distributed_over_two_host_devices_in_a_subprocess():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _TWO_DEVICES], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("OK")


def test_docs_examples_run():
    text = (Path(__file__).resolve().parents[2] / "docs" / "runners.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 8
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/runners.md", "exec"), namespace)
