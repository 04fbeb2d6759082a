"""Lookup tables against SciPy (interp, PchipInterpolator, RegularGridInterpolator), gradients, fitting."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.interpolate as si

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.metadata import get_block_info
from jaxonomy.library.base import SourceBlock
from jaxonomy.library import tables
from jaxonomy.library.tables import (
    InterpolationUsingPrelookup,
    LookupTable1d,
    LookupTable2d,
    LookupTableND,
    Prelookup,
    PrelookupInverse,
    TableSearch,
    fit_lookup_table_1d,
    fit_lookup_table_2d,
    fit_table_1d_with_grid,
)

X = np.array([0.0, 0.5, 1.3, 2.0, 3.1, 4.0])
Y = np.array([0.0, 1.0, 0.7, 0.7, 2.5, 1.0])
# Query points avoiding midpoints (ties of 'nearest'), both inside and outside the breakpoints.
U = np.linspace(-1.0, 5.0, 601) + 1e-4


def evaluate(block, *inputs, **params):
    """The block's output at the given inputs, with parameters overriding the defaults."""
    ctx = block.create_context()
    p = dict(ctx.parameters)
    p.update(params)
    return block.output_ports[0].callback(ctx.time, ctx.state, *inputs, **p)


def end_lines(u):
    left = Y[0] + (u - X[0]) * (Y[1] - Y[0]) / (X[1] - X[0])
    right = Y[-1] + (u - X[-1]) * (Y[-1] - Y[-2]) / (X[-1] - X[-2])
    return np.where(u < X[0], left, right)


@pytest.mark.parametrize("interpolation", ["linear", "pchip", "nearest", "flat"])
@pytest.mark.parametrize("extrapolation", ["clip", "linear", "nan"])
def test_lookup_table_1d_matches_scipy(interpolation, extrapolation):
    block = LookupTable1d(X, Y, interpolation, extrapolation=extrapolation)
    got = np.asarray(evaluate(block, jnp.asarray(U)))
    inside = (U >= X[0]) & (U <= X[-1])
    reference = {
        "linear": lambda u: np.interp(u, X, Y),
        "pchip": si.PchipInterpolator(X, Y),
        "nearest": si.interp1d(X, Y, kind="nearest"),
        "flat": si.interp1d(X, Y, kind="previous"),
    }[interpolation]
    np.testing.assert_allclose(got[inside], reference(U[inside]), atol=1e-14)
    outside = ~inside
    expected = {"clip": np.where(U[outside] < X[0], Y[0], Y[-1]), "linear": end_lines(U[outside]),
                "nan": np.full(outside.sum(), np.nan)}[extrapolation]
    np.testing.assert_allclose(got[outside], expected, atol=1e-14)


def test_pchip_gradients_match_finite_differences():
    # No flat segment: pchip's node slopes have a kink in the values where a secant slope is 0.
    values = np.array([0.0, 1.0, 0.7, 0.9, 2.5, 1.0])
    block = LookupTable1d(X, values, "pchip", extrapolation="linear")
    f = lambda y, u: evaluate(block, u, output_array=y)  # noqa: E731
    eps = 1e-6
    for u in (0.2, 1.0, 2.6, 3.7, 4.5):
        g_y, g_u = jax.grad(f, argnums=(0, 1))(jnp.asarray(values), jnp.asarray(u))
        fd_y = [(f(values + eps * e, u) - f(values - eps * e, u)) / (2 * eps) for e in np.eye(len(values))]
        fd_u = (f(values, u + eps) - f(values, u - eps)) / (2 * eps)
        np.testing.assert_allclose(g_y, fd_y, atol=1e-7)
        assert float(g_u) == pytest.approx(float(fd_u), abs=1e-7)
    # PchipInterpolator's derivative agrees inside the table.
    g_u = jax.grad(lambda u: f(jnp.asarray(values), u))(2.6)
    assert float(g_u) == pytest.approx(float(si.PchipInterpolator(X, values).derivative()(2.6)), abs=1e-12)


def test_piecewise_constant_table_switches_at_located_events():
    builder = jx.DiagramBuilder()
    clock = builder.add(SourceBlock(lambda t: t, name="clock"))
    flat = builder.add(LookupTable1d(X, Y, "flat", name="flat"))
    builder.connect(clock.output_ports[0], flat.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 5.0), recorded_signals={"y": flat.output_ports[0]})
    jumps = res.time[1:][np.diff(res.time) == 0]
    np.testing.assert_allclose(jumps, X[1:], atol=1e-9)
    assert res.stats.event_counts["flat.cell"] == len(X) - 1


GX = np.array([0.0, 1.0, 2.5, 3.0])
GY = np.array([-1.0, 0.0, 2.0])
TABLE = np.random.default_rng(0).normal(size=(4, 3))
POINTS = np.random.default_rng(1).uniform(-2.0, 4.0, size=(300, 2))


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
@pytest.mark.parametrize("extrapolation, fill", [("linear", None), ("nan", np.nan), ("clip", "clip")])
def test_lookup_table_2d_matches_regular_grid_interpolator(interpolation, extrapolation, fill):
    block = LookupTable2d(GX, GY, TABLE, interpolation=interpolation, extrapolation=extrapolation)
    got = np.asarray(evaluate(block, jnp.asarray(POINTS[:, 0]), jnp.asarray(POINTS[:, 1])))
    points = POINTS
    if fill == "clip":  # clipping the query to the grid is what "clip" means
        points = np.stack([np.clip(POINTS[:, 0], GX[0], GX[-1]), np.clip(POINTS[:, 1], GY[0], GY[-1])], 1)
        fill = None
    rgi = si.RegularGridInterpolator((GX, GY), TABLE, method=interpolation, bounds_error=False, fill_value=fill)
    np.testing.assert_allclose(got, rgi(points), atol=1e-13)


def test_lookup_table_2d_gradients_match_finite_differences():
    block = LookupTable2d(GX, GY, TABLE)
    f = lambda table, x, y: evaluate(block, x, y, output_table_array=table)  # noqa: E731
    g_t, g_x, g_y = jax.grad(f, argnums=(0, 1, 2))(jnp.asarray(TABLE), 1.7, 0.6)
    eps = 1e-6
    fd_x = (f(TABLE, 1.7 + eps, 0.6) - f(TABLE, 1.7 - eps, 0.6)) / (2 * eps)
    fd_y = (f(TABLE, 1.7, 0.6 + eps) - f(TABLE, 1.7, 0.6 - eps)) / (2 * eps)
    assert float(g_x) == pytest.approx(float(fd_x), rel=1e-6) and float(g_y) == pytest.approx(float(fd_y), rel=1e-6)
    # d value / d table is the bilinear weight of each node.
    weights = np.zeros_like(TABLE)
    for i in range(4):
        for j in range(3):
            unit = np.zeros_like(TABLE)
            unit[i, j] = 1.0
            weights[i, j] = si.RegularGridInterpolator((GX, GY), unit)([1.7, 0.6])[0]
    np.testing.assert_allclose(g_t, weights, atol=1e-14)


def test_lookup_table_nd_matches_regular_grid_interpolator():
    axes = [np.array([0.0, 1.0, 3.0]), np.array([-1.0, 1.0]), np.array([0.0, 0.5, 1.0, 2.0])]
    table = np.random.default_rng(2).normal(size=(3, 2, 4))
    points = np.random.default_rng(3).uniform(-0.5, 3.5, size=(50, 3))
    for interpolation in ("linear", "nearest"):
        block = LookupTableND(axes, table, interpolation=interpolation, extrapolation="linear")
        got = np.array([evaluate(block, jnp.asarray(p)) for p in points])
        rgi = si.RegularGridInterpolator(axes, table, method=interpolation, bounds_error=False, fill_value=None)
        np.testing.assert_allclose(got, rgi(points), atol=1e-13)
    grad = jax.grad(lambda p: evaluate(LookupTableND(axes, table), p))(jnp.asarray([1.2, 0.3, 1.4]))
    eps = 1e-6
    fd = [(evaluate(LookupTableND(axes, table), jnp.asarray([1.2, 0.3, 1.4]) + eps * e)
           - evaluate(LookupTableND(axes, table), jnp.asarray([1.2, 0.3, 1.4]) - eps * e)) / (2 * eps)
          for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_prelookup_interpolation_inverse_and_search():
    pre = Prelookup(X)
    result = evaluate(pre, jnp.asarray(U))
    interp = InterpolationUsingPrelookup(Y)
    np.testing.assert_allclose(evaluate(interp, result), np.interp(U, X, Y), atol=1e-14)
    pre_lin = Prelookup(X, extrapolation="linear")
    np.testing.assert_allclose(evaluate(interp, evaluate(pre_lin, jnp.asarray(U))),
                               evaluate(LookupTable1d(X, Y, "linear", extrapolation="linear"), jnp.asarray(U)),
                               atol=1e-13)
    # 2-D: two prelookups feed one table.
    px, py = Prelookup(GX), Prelookup(GY)
    interp2 = InterpolationUsingPrelookup(TABLE)
    got = evaluate(interp2, evaluate(px, jnp.asarray(POINTS[:, 0])), evaluate(py, jnp.asarray(POINTS[:, 1])))
    np.testing.assert_allclose(got, evaluate(LookupTable2d(GX, GY, TABLE), POINTS[:, 0], POINTS[:, 1]), atol=1e-13)
    # Inverse: interpolating the table at the inverse prelookup gives the value back.
    for values in (np.array([0.0, 1.0, 4.0, 9.0]), np.array([5.0, 2.0, 1.5, -1.0])):
        inv = PrelookupInverse(values)
        y = np.linspace(values.min(), values.max(), 37)
        back = evaluate(InterpolationUsingPrelookup(values), evaluate(inv, jnp.asarray(y)))
        np.testing.assert_allclose(back, y, atol=1e-13)
    # Search: interval index, clipped to the table.
    for mode in ("binary", "linear"):
        idx = np.asarray(evaluate(TableSearch(X, mode=mode), jnp.asarray(U)))
        np.testing.assert_array_equal(idx, np.clip(np.searchsorted(X, U, side="right") - 1, 0, len(X) - 2))
    assert float(jax.grad(lambda u: evaluate(pre, u).fraction)(0.9)) == pytest.approx(1.0 / 0.8)


def test_fitting_recovers_least_squares_values():
    rng = np.random.default_rng(4)
    x = rng.uniform(0.0, 1.0, 400)
    y = np.sin(4.0 * x) + 0.05 * rng.normal(size=x.size)
    breakpoints = np.linspace(0.0, 1.0, 9)
    design = np.stack([np.interp(x, breakpoints, e) for e in np.eye(breakpoints.size)], axis=1)
    exact = np.linalg.lstsq(design, y, rcond=None)[0]
    np.testing.assert_allclose(fit_lookup_table_1d(x, y, breakpoints), exact, atol=1e-6)
    np.testing.assert_allclose(fit_lookup_table_1d(x, y, breakpoints, method="adam", steps=4000, learning_rate=0.02),
                               exact, atol=1e-4)
    block = LookupTable1d.fit_from_data(x, y, breakpoints, interpolation="pchip", name="fitted")
    assert block.name == "fitted"
    residual = np.asarray(evaluate(block, jnp.asarray(x))) - y
    assert np.sqrt(np.mean(residual**2)) < 0.06  # about the noise level
    grid, values = fit_table_1d_with_grid(x, y, num_breakpoints=9)
    np.testing.assert_allclose(grid, np.linspace(x.min(), x.max(), 9))
    assert values.shape == (9,)
    # 2-D: the bilinear interpolant is linear in the table values.
    px, py = rng.uniform(0, 3, 300), rng.uniform(-1, 2, 300)
    z = np.cos(px) * py + 0.01 * rng.normal(size=300)
    design = np.stack([si.RegularGridInterpolator((GX, GY), e.reshape(4, 3))(np.c_[px, py]) for e in np.eye(12)], 1)
    exact = np.linalg.lstsq(design, z, rcond=None)[0].reshape(4, 3)
    np.testing.assert_allclose(fit_lookup_table_2d(px, py, z, GX, GY), exact, atol=1e-6)


def test_blocks_build_from_their_example_arguments():
    for cls in (LookupTable1d, LookupTable2d, LookupTableND, Prelookup, InterpolationUsingPrelookup,
                PrelookupInverse, TableSearch):
        info = get_block_info(cls)
        assert info is not None and info.category == "tables"
        cls(**info.example_args)
    assert "fit_lookup_table_nd" in tables.__all__


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: LookupTable1d([0.0, 1.0], [0.0, 1.0], "cubic", name="t"),
         ["LookupTable1d 't'", "interpolation='cubic'"]),
        (lambda: LookupTable1d([0.0, 1.0], [0.0, 1.0], "linear", extrapolation="hold", name="t"),
         ["LookupTable1d 't'", "extrapolation='hold'"]),
        (lambda: LookupTable1d([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], "linear", name="t"),
         ["LookupTable1d 't'", "input_array", "strictly increasing", "input_array[1]=2.0"]),
        (lambda: LookupTable1d([0.0, 1.0, 2.0], [0.0, 1.0], "linear", name="t"),
         ["LookupTable1d 't'", "output_array", "(2,)", "(3,)"]),
        (lambda: LookupTable2d([0.0, 1.0], [0.0, 1.0], np.zeros((3, 2)), name="t"),
         ["LookupTable2d 't'", "(3, 2)", "(2, 2)"]),
        (lambda: LookupTable2d([0.0, 1.0], [0.0, 1.0], np.zeros((2, 2)), interpolation="pchip", name="t"),
         ["LookupTable2d 't'", "interpolation='pchip'"]),
        (lambda: LookupTableND([[0.0, 1.0], [1.0, 0.0]], np.zeros((2, 2)), name="t"),
         ["LookupTableND 't'", "grid_axes[1]", "strictly increasing"]),
        (lambda: Prelookup([0.0], name="p"), ["Prelookup 'p'", "input_array", "at least 2"]),
        (lambda: PrelookupInverse([0.0, 1.0, 0.5], name="p"), ["PrelookupInverse 'p'", "output_array", "monotone"]),
        (lambda: TableSearch([0.0, 1.0], mode="hash", name="s"), ["TableSearch 's'", "mode='hash'"]),
        (lambda: InterpolationUsingPrelookup([1.0], name="i"), ["InterpolationUsingPrelookup 'i'", "output_array"]),
    ],
)
def test_validation_errors_name_block_parameter_and_value(build, words):
    with pytest.raises(ParameterError) as info:
        build()
    for word in words:
        assert word in str(info.value)


def test_fit_errors_name_the_problem():
    with pytest.raises(ParameterError, match="3 input points but 2 output values"):
        fit_lookup_table_1d([0.0, 0.5, 1.0], [1.0, 2.0], [0.0, 1.0])
    with pytest.raises(ParameterError, match="method='newton'"):
        fit_lookup_table_1d([0.0, 1.0], [1.0, 2.0], [0.0, 1.0], method="newton")
