"""Solvers: order of convergence, non-stiff accuracy, stiff problems against SciPy Radau, DAEs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxonomy as jx


class Oscillator(jx.LeafSystem):
    """x'' = -w^2 x, x(0)=1, x'(0)=0: x = cos(w t)."""

    def __init__(self, w=2.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("w", w)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, w):
        x, v = state.continuous_state
        return jnp.array([v, -(w**2) * x])


class Robertson(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0, 0.0]), ode=self._ode)

    def _ode(self, time, state):
        y1, y2, y3 = state.continuous_state
        return jnp.array([-0.04 * y1 + 1e4 * y2 * y3, 0.04 * y1 - 1e4 * y2 * y3 - 3e7 * y2**2, 3e7 * y2**2])


class StiffVanDerPol(jx.LeafSystem):
    def __init__(self, mu=1000.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mu", mu)
        self.declare_continuous_state(default_value=jnp.array([2.0, 0.0]), ode=self._ode)

    def _ode(self, time, state, mu):
        x, v = state.continuous_state
        return jnp.array([v, mu * (1 - x * x) * v - x])


def _final_error(method: str, h: float) -> float:
    osc = Oscillator()
    # A huge tolerance lets the step cap alone set the step: a fixed-step run.
    opts = jx.SimulatorOptions(ode_solver_method=method, max_minor_step_size=h, rtol=1e3, atol=1e3)
    res = jx.simulate(osc, osc.create_context(), (0.0, 2.0), options=opts)
    return float(abs(res.context.continuous_state[0] - np.cos(4.0)))


@pytest.mark.parametrize("method, order", [("rk4", 4), ("dopri5", 5), ("tsit5", 5)])
def test_order_of_convergence(method, order):
    errors = [_final_error(method, h) for h in (0.05, 0.025, 0.0125)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - order) < 0.35), rates


@pytest.mark.parametrize("method", ["dopri5", "tsit5", "bdf"])
def test_tolerance_controls_error(method):
    osc = Oscillator()
    errs = []
    for rtol in (1e-5, 1e-8):
        opts = jx.SimulatorOptions(ode_solver_method=method, rtol=rtol, atol=rtol)
        res = jx.simulate(osc, osc.create_context(), (0.0, 10.0), options=opts)
        errs.append(abs(float(res.context.continuous_state[0]) - np.cos(20.0)))
    assert errs[1] < errs[0] / 50
    assert errs[1] < 1e-5


def test_exponential_decay_nonstiff():
    class Decay(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_dynamic_parameter("k", 1.5)
            self.declare_continuous_state(default_value=jnp.array([1.0, 2.0, 3.0]), ode=self._ode)

        def _ode(self, time, state, k):
            return -k * state.continuous_state

    blk = Decay()
    res = jx.simulate(blk, blk.create_context(), (0.0, 3.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    np.testing.assert_allclose(res.context.continuous_state, np.array([1, 2, 3]) * np.exp(-4.5), rtol=1e-9)


def _radau(f, y0, tf):
    return solve_ivp(f, (0, tf), y0, method="Radau", rtol=1e-10, atol=1e-14).y[:, -1]


def test_robertson_against_radau():
    def f(t, y):
        return [-0.04 * y[0] + 1e4 * y[1] * y[2], 0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2, 3e7 * y[1] ** 2]

    ref = _radau(f, [1.0, 0.0, 0.0], 1e5)
    blk = Robertson()
    opts = jx.SimulatorOptions(ode_solver_method="bdf", rtol=1e-8, atol=1e-12)
    res = jx.simulate(blk, blk.create_context(), (0.0, 1e5), options=opts)
    np.testing.assert_allclose(res.context.continuous_state, ref, rtol=1e-5)
    assert res.stats.accepted_steps < 2000


def test_stiff_van_der_pol_against_radau():
    ref = solve_ivp(lambda t, y: [y[1], 1000 * (1 - y[0] ** 2) * y[1] - y[0]], (0, 3000), [2.0, 0.0],
                    method="Radau", rtol=1e-10, atol=1e-10).y[:, -1]
    blk = StiffVanDerPol()
    opts = jx.SimulatorOptions(ode_solver_method="stiff", rtol=1e-8, atol=1e-8)
    res = jx.simulate(blk, blk.create_context(), (0.0, 3000.0), options=opts)
    np.testing.assert_allclose(res.context.continuous_state, ref, rtol=1e-4, atol=1e-6)


def test_mass_matrix_dae_uses_bdf():
    """x' = z, 0 = z + x (an index-1 DAE): x = exp(-t), z = -x."""

    class DAE(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array([1.0, -1.0]), ode=self._rhs,
                                          mass_matrix=jnp.array([1.0, 0.0]))
            self.declare_continuous_state_output()

        def _rhs(self, time, state):
            x, z = state.continuous_state
            return jnp.array([z, z + x])

    blk = DAE()
    assert blk.has_mass_matrix
    res = jx.simulate(blk, blk.create_context(), (0.0, 2.0), options=jx.SimulatorOptions(rtol=1e-8, atol=1e-10),
                      recorded_signals={"x": blk.output_ports[0]})
    x, z = np.asarray(res.context.continuous_state)
    np.testing.assert_allclose([x, z], [np.exp(-2.0), -np.exp(-2.0)], rtol=1e-6)
    np.testing.assert_allclose(res.outputs["x"][:, 0], np.exp(-res.time), rtol=1e-5)
    with pytest.raises(jx.JaxonomyError, match="mass matrix"):
        jx.simulate(blk, blk.create_context(), (0.0, 1.0), options=jx.SimulatorOptions(ode_solver_method="dopri5"))


def test_dense_output_locates_events_to_1e9():
    """A guard on x = cos(2t) crossing zero at t = pi/4 + k pi/2."""

    class Osc(Oscillator):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_zero_crossing(lambda t, s, **p: s.continuous_state[0], direction="crosses_zero")

    blk = Osc()
    res = jx.simulate(blk, blk.create_context(), (0.0, 5.0), options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12),
                      recorded_signals={"x": blk.output_ports[0]})
    t = res.time
    found = t[1:][np.diff(t) == 0]
    expected = np.pi / 4 + np.arange(3) * np.pi / 2  # crossings before t = 5
    np.testing.assert_allclose(found, expected, atol=1e-9, rtol=0)


@pytest.mark.parametrize("method", ["dopri5", "bdf"])
def test_projection_keeps_the_state_on_its_manifold(method):
    """x' = (-y, x) on the unit circle, with a retraction after every step."""

    class Circle(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]),
                                          ode=lambda t, s: jnp.array([-s.continuous_state[1], s.continuous_state[0]]),
                                          project=lambda x: x / jnp.linalg.norm(x))
            self.declare_continuous_state_output()

    blk = Circle()
    opts = jx.SimulatorOptions(ode_solver_method=method, rtol=1e-3, atol=1e-6)
    res = jx.simulate(blk, blk.create_context(), (0.0, 20.0), options=opts, recorded_signals={"x": blk.output_ports[0]})
    norms = np.linalg.norm(res.outputs["x"], axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-14)
    np.testing.assert_allclose(res.context.continuous_state, [np.cos(20.0), np.sin(20.0)], atol=0.05)


@pytest.mark.parametrize("method", ["dopri5", "tsit5", "bdf"])
def test_dense_output_inside_every_step_including_order_and_size_changes(method):
    """The interpolant of each accepted step, at its midpoint, against the exact
    cos(w t). BDF rescales its differences when the order or step size changes;
    its dense output must be the step's own polynomial, taken before that."""
    from jaxonomy.simulation.solvers.base import Tolerances
    from jaxonomy.simulation.solvers.bdf import BDF
    from jaxonomy.simulation.solvers.dopri5 import Dopri5
    from jaxonomy.simulation.solvers.tsit5 import Tsit5

    w = 2.0
    solver = {"bdf": BDF, "dopri5": Dopri5, "tsit5": Tsit5}[method]()
    tol = Tolerances(rtol=1e-8, atol=1e-10, h_min=0.0, h_max=np.inf)

    def rhs(t, x):
        return jnp.array([x[1], -(w**2) * x[0]])

    attempt = jax.jit(lambda t, x, h, aux: solver.attempt(rhs, t, x, h, aux, tol))
    midpoint = jax.jit(lambda dense: solver.interpolate(dense, 0.5))
    t, x, h = 0.0, jnp.array([1.0, 0.0]), 1e-4
    aux = solver.init(rhs, t, x)
    checked, orders = 0, set()
    while t < 2.0 and checked < 400:
        res = attempt(t, x, h, aux)
        if bool(res.accepted):
            mid = float(midpoint(res.dense)[0])
            assert mid == pytest.approx(np.cos(w * (t + 0.5 * h)), abs=2e-6), (t, h)
            checked += 1
            if method == "bdf":
                orders.add(int(res.aux.order))
            t, x = t + h, res.x1
        aux, h = res.aux, float(res.h_next)
    assert checked > 20
    if method == "bdf":
        assert len(orders) >= 3  # the run went through order changes


@pytest.mark.parametrize("method", ["dopri5", "tsit5", pytest.param("bdf", marks=pytest.mark.slow), "rk4"])
def test_gradients_through_each_solver_match_the_closed_form(method):
    """d x(1) / dk of x' = -k x, x(0) = 1: -exp(-k). BDF once gave 1.7e10 here: its
    history rescaling carried the derivative of its step-size control."""
    decay = jx.Decay(k=2.0, x0=1.0)

    def final(k, reverse):
        opts = jx.SimulatorOptions(ode_solver_method=method, rtol=1e-10, atol=1e-12, max_steps=4000,
                                   enable_autodiff=reverse, max_minor_step_size=1e-3 if method == "rk4" else None)
        ctx = decay.create_context().with_parameter("k", k)
        return jnp.sum(jx.simulate(decay, ctx, (0.0, 1.0), options=opts).context.continuous_state)

    exact = -np.exp(-2.0)
    assert float(jax.grad(lambda k: final(k, True))(2.0)) == pytest.approx(exact, rel=1e-6)
    assert float(jax.jacfwd(lambda k: final(k, False))(2.0)) == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("method", ["dopri5", "tsit5"])
def test_explicit_pairs_integrate_a_constant_derivative_without_weight_rounding(method):
    """Their weighted sums run over k_j - k1: a constant derivative c gives x + h c
    with the one rounding of that expression, however long the step. Summing
    b_j k_j directly was some 20 ulps off (the b_j do not sum to 1 in floats)."""
    from jaxonomy.simulation.solvers.base import Tolerances
    from jaxonomy.simulation.solvers.dopri5 import Dopri5
    from jaxonomy.simulation.solvers.tsit5 import Tsit5

    solver = {"dopri5": Dopri5, "tsit5": Tsit5}[method]()
    tol = Tolerances(rtol=1e-6, atol=1e-8, h_min=0.0, h_max=np.inf)
    rng = np.random.default_rng(0)
    for _ in range(20):
        c, x0, h = rng.normal(size=3) * np.array([10.0, 5.0, 1.0])
        h = abs(h) + 0.1

        def rhs(t, x):
            return jnp.full_like(x, c)

        x = jnp.array([x0])
        res = solver.attempt(rhs, 0.0, x, h, solver.init(rhs, 0.0, x), tol)
        assert float(res.x1[0]) == x0 + h * c
        assert float(solver.interpolate(res.dense, 1.0)[0]) == pytest.approx(x0 + h * c, abs=1e-14)
        assert float(solver.interpolate(res.dense, 0.3)[0]) == pytest.approx(x0 + 0.3 * h * c, abs=1e-14)


def test_tsit5_step_and_interpolant_match_diffrax():
    """One Tsit5 step of the Van der Pol equation against diffrax's Tsit5 (an
    independent implementation of the same tableau): the solution, the error
    estimate's size and the interpolant at five points, to rounding."""
    diffrax = pytest.importorskip("diffrax")
    from jaxonomy.simulation.solvers.base import Tolerances
    from jaxonomy.simulation.solvers.tsit5 import Tsit5

    def rhs(t, x):
        return jnp.array([x[1], 1.3 * (1 - x[0] ** 2) * x[1] - x[0] + 0.1 * t])

    x0, h = jnp.array([0.4, 1.7]), 0.2
    solver = Tsit5()
    tol = Tolerances(rtol=1e-4, atol=1e-4, h_min=0.0, h_max=np.inf)
    ours = solver.attempt(rhs, 0.5, x0, h, solver.init(rhs, 0.5, x0), tol)
    term = diffrax.ODETerm(lambda t, x, args: rhs(t, x))
    ref = diffrax.Tsit5()
    y1, y_error, dense_info, _, _ = ref.step(term, 0.5, 0.5 + h, x0, None, ref.init(term, 0.5, 0.5 + h, x0, None),
                                             False)
    np.testing.assert_allclose(ours.x1, y1, rtol=1e-14, atol=1e-15)
    interp = ref.interpolation_cls(t0=0.5, t1=0.5 + h, **dense_info)
    for theta in (0.0, 0.1, 0.37, 0.8, 1.0):
        np.testing.assert_allclose(solver.interpolate(ours.dense, theta), interp.evaluate(0.5 + theta * h),
                                   rtol=1e-13, atol=1e-14)
    # The error estimate, h * sum (b - b_hat) k, is diffrax's y_error; the accepted
    # step keeps its scaled norm for the step-size controller.
    scale = tol.atol + tol.rtol * jnp.maximum(jnp.abs(x0), jnp.abs(y1))
    norm = float(jnp.sqrt(jnp.mean((y_error / scale) ** 2)))
    assert 1e-3 < norm < 1.0 and bool(ours.accepted)
    assert float(ours.aux[1]) == pytest.approx(norm, rel=1e-9)


@pytest.mark.parametrize("n", [1, 2, 5, 8, 9, 20])
def test_bdf_linear_solve_matches_numpy(n):
    """BDF's Newton solve from LU factors and their permutation (written-out
    substitution up to 8 unknowns, triangular solves above), on matrices that
    need row exchanges, against numpy.linalg.solve."""
    from jaxonomy.simulation.solvers.bdf import _lu_solve

    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, n))
    a[0, 0] = 1e-12  # the first pivot must come from another row
    b = rng.normal(size=n)
    lu, _, perm = jax.lax.linalg.lu(jnp.asarray(a))
    x = jax.jit(_lu_solve)((lu, perm), jnp.asarray(b))
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
