"""Lookup tables: 1-D (linear, pchip, nearest, flat), 2-D and N-D grids, prelookup and search.

All tables are differentiable with respect to their inputs and their table
values (linear and pchip; nearest and flat are piecewise constant in the
input). The interpolation kernels (`interpolate_1d`, `interpolate_grid`,
`pchip_slopes`) are plain functions, used by the blocks and by the fitting
functions in `lookup_table_fitting`.

Outside the breakpoints, `extrapolation` chooses: "clip" holds the end
values, "linear" continues the end segment's straight line (on grids: the
edge cell's multilinear formula, as `scipy.interpolate.RegularGridInterpolator`
with `fill_value=None`), "nan" gives NaN. Piecewise-constant tables
(nearest, flat) declare a zero crossing on their selected cell, so the solver
stops where the output jumps.
"""

from __future__ import annotations

import itertools
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import block_error as _error

__all__ = [
    "LookupTable1d",
    "LookupTable2d",
    "LookupTableND",
    "Prelookup",
    "PrelookupResult",
    "InterpolationUsingPrelookup",
    "PrelookupInverse",
    "TableSearch",
    "interpolate_1d",
    "interpolate_grid",
    "pchip_slopes",
]

INTERPOLATIONS_1D = ("linear", "pchip", "nearest", "flat")
INTERPOLATIONS_GRID = ("linear", "nearest", "flat")
EXTRAPOLATIONS = ("clip", "linear", "nan")

_EXTRAPOLATION_DOC = ParamDoc("Outside the breakpoints: hold the end values, continue the end segment "
                              "linearly, or NaN.", choices=EXTRAPOLATIONS)
_DTYPE_DOC = ParamDoc("Optional dtype of the output.", type="str")


# -- kernels -----------------------------------------------------------------------
def _segment(grid, u):
    """Index of the segment [grid[i], grid[i+1]] holding u (clipped to the end segments) and the
    fraction of the way through it (unclipped: < 0 or > 1 outside)."""
    n = grid.shape[0]
    i = jnp.clip(jnp.searchsorted(grid, u, side="right") - 1, 0, n - 2)
    x0, x1 = grid[i], grid[i + 1]
    return i, (u - x0) / (x1 - x0)


def pchip_slopes(x, y):
    """Node derivatives of the monotone piecewise-cubic Hermite interpolant (Fritsch-Carlson with
    the weighted harmonic mean inside and the three-point rule at the ends), the same as
    `scipy.interpolate.PchipInterpolator`."""
    x, y = jnp.asarray(x, float), jnp.asarray(y, float)
    h = jnp.diff(x)
    m = jnp.diff(y) / h
    if x.shape[0] == 2:
        return jnp.stack([m[0], m[0]])
    s = jnp.sign(m)
    flat = (s[1:] != s[:-1]) | (m[1:] == 0) | (m[:-1] == 0)
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    m_prev = jnp.where(flat, 1.0, m[:-1])
    m_next = jnp.where(flat, 1.0, m[1:])
    inner = jnp.where(flat, 0.0, (w1 + w2) / (w1 / m_prev + w2 / m_next))

    def edge(h0, h1, m0, m1):
        d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        d = jnp.where(jnp.sign(d) != jnp.sign(m0), 0.0, d)
        return jnp.where((jnp.sign(m0) != jnp.sign(m1)) & (jnp.abs(d) > 3 * jnp.abs(m0)), 3 * m0, d)

    first = edge(h[0], h[1], m[0], m[1])
    last = edge(h[-1], h[-2], m[-1], m[-2])
    return jnp.concatenate([first[None], inner, last[None]])


def _extrapolate(u, inside, left, right, lo, hi, extrapolation):
    if extrapolation == "clip":
        return inside
    if extrapolation == "nan":
        return jnp.where((u < lo) | (u > hi), jnp.nan, inside)
    return jnp.where(u < lo, left, jnp.where(u > hi, right, inside))


def _upper_node(frac, interpolation):
    """Whether 'nearest' or 'flat' picks the upper node of a cell at fraction `frac` into it. 'nearest'
    resolves a tie exactly half-way to the lower node (as Jaxonomy 3.1); 'flat' takes the upper node only on it."""
    return frac > 0.5 if interpolation == "nearest" else frac >= 1.0


def interpolate_1d(x, y, u, interpolation="linear", extrapolation="clip"):
    """`y(u)` from breakpoints `x` (strictly increasing) and values `y`, elementwise in `u`."""
    x, y, u = jnp.asarray(x, float), jnp.asarray(y), jnp.asarray(u, float)
    lo, hi = x[0], x[-1]
    uc = jnp.clip(u, lo, hi)
    i, frac = _segment(x, uc)
    y0, y1 = y[i], y[i + 1]
    if interpolation == "linear":
        inside = y0 + frac * (y1 - y0)
    elif interpolation == "nearest":
        inside = jnp.where(_upper_node(frac, "nearest"), y1, y0)
    elif interpolation == "flat":
        inside = jnp.where(_upper_node(frac, "flat"), y1, y0)
    elif interpolation == "pchip":
        d = pchip_slopes(x, y)
        h = x[i + 1] - x[i]
        t = frac
        t2, t3 = t * t, t * t * t
        inside = ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * h * d[i] + (-2 * t3 + 3 * t2) * y1
                  + (t3 - t2) * h * d[i + 1])
    else:  # pragma: no cover - validated by the blocks
        raise ValueError(f"interpolation={interpolation!r} is not 'linear', 'nearest', 'flat' or 'pchip'")
    left = y[0] + (u - lo) * (y[1] - y[0]) / (x[1] - x[0])
    right = y[-1] + (u - hi) * (y[-1] - y[-2]) / (x[-1] - x[-2])
    return _extrapolate(u, inside, left, right, lo, hi, extrapolation)


def interpolate_grid(axes: Sequence, table, point, interpolation="linear", extrapolation="clip"):
    """Value of `table` (shape `(len(a) for a in axes)`) at `point` (one coordinate per axis):
    multilinear, nearest-node or flat (the node at or below the point on every axis)."""
    table = jnp.asarray(table)
    idx, fracs, outside = [], [], jnp.asarray(False)
    for k, axis in enumerate(axes):
        axis = jnp.asarray(axis, float)
        p = jnp.asarray(point[k], float)
        outside = outside | (p < axis[0]) | (p > axis[-1])
        if extrapolation != "linear" or interpolation != "linear":
            p = jnp.clip(p, axis[0], axis[-1])
        i, frac = _segment(axis, p)
        idx.append(i)
        fracs.append(frac)
    if interpolation == "linear":
        value = 0.0
        for corner in itertools.product((0, 1), repeat=len(axes)):
            weight = 1.0
            for c, f in zip(corner, fracs):
                weight = weight * (f if c else 1.0 - f)
            value = value + weight * table[tuple(i + c for i, c in zip(idx, corner))]
    else:
        value = table[tuple(i + _upper_node(f, interpolation).astype(i.dtype) for i, f in zip(idx, fracs))]
    if extrapolation == "nan":
        value = jnp.where(outside, jnp.nan, value)
    return value


def _cell_guard(index):
    """A scalar that changes whenever the selected table cell changes (for an edge-detection event)."""
    index = jnp.asarray(index, float)
    if index.ndim == 0:
        return index
    return jnp.sum(index.ravel() * (1.0 + jnp.arange(index.size) * np.pi))


# -- validation --------------------------------------------------------------------
def _check_choice(block, name, value, choices):
    if value not in choices:
        raise _error(block, f"{name}={value!r} is not one of {list(choices)}")


def _check_axis(block, name, values) -> np.ndarray:
    axis = np.asarray(resolve(values), dtype=float)
    if axis.ndim != 1 or axis.size < 2:
        raise _error(block, f"{name} must be a 1-D array of at least 2 breakpoints, got shape {axis.shape}")
    if not np.all(np.diff(axis) > 0):
        bad = int(np.argmin(np.diff(axis) > 0))
        raise _error(block, f"{name} must be strictly increasing; {name}[{bad}]={float(axis[bad])!r} >= "
                            f"{name}[{bad + 1}]={float(axis[bad + 1])!r}")
    return axis


def _cast(value, dtype):
    return value if dtype is None else jnp.asarray(value, dtype)


# -- blocks ------------------------------------------------------------------------
@block_info(
    category="tables",
    summary="1-D lookup table y = f(u) through the points (input_array, output_array).",
    description=(
        "Interpolation 'linear'; 'pchip' (monotone cubic, as scipy's PchipInterpolator); 'nearest' (nearest "
        "breakpoint; a tie half-way goes to the lower one); 'flat' (value of the breakpoint at or below u). "
        "Elementwise in u. "
        "Both arrays are dynamic parameters, and the output is differentiable in u and output_array. "
        "LookupTable1d.fit_from_data fits output_array to data."
    ),
    parameters={
        "input_array": "Breakpoints (1-D, strictly increasing).",
        "output_array": "Values at the breakpoints (same length).",
        "interpolation": ParamDoc("Interpolation between breakpoints.", choices=INTERPOLATIONS_1D),
        "dtype": _DTYPE_DOC,
        "extrapolation": _EXTRAPOLATION_DOC,
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Table value at u.", shape="shape of u")],
    example="LookupTable1d([0.0, 1.0, 2.0], [0.0, 1.0, 4.0], interpolation='linear')",
    example_args={"input_array": [0.0, 1.0, 2.0], "output_array": [0.0, 1.0, 4.0], "interpolation": "linear"},
)
class LookupTable1d(LeafSystem):
    def __init__(self, input_array, output_array, interpolation, dtype=None, extrapolation="clip", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "interpolation", interpolation, INTERPOLATIONS_1D)
        _check_choice(self, "extrapolation", extrapolation, EXTRAPOLATIONS)
        x = _check_axis(self, "input_array", input_array)
        y = np.asarray(resolve(output_array), dtype=float)
        if y.shape != x.shape:
            raise _error(self, f"output_array has shape {y.shape} but input_array has shape {x.shape}; give one "
                               "value per breakpoint")
        self.declare_dynamic_parameter("input_array", x)
        self.declare_dynamic_parameter("output_array", y)
        self.declare_static_parameters(interpolation=interpolation, extrapolation=extrapolation)
        self._interpolation, self._extrapolation = interpolation, extrapolation
        self.declare_input_port()
        self.declare_output_port(
            lambda t, s, u, input_array, output_array: _cast(
                interpolate_1d(input_array, output_array, u, interpolation, extrapolation), dtype),
            requires_inputs=True)
        if interpolation in ("nearest", "flat"):
            def cell(t, s, u, input_array, output_array):
                uc = jnp.clip(jnp.asarray(u, float), input_array[0], input_array[-1])
                i, frac = _segment(input_array, uc)
                return _cell_guard(i + _upper_node(frac, interpolation))

            self.declare_zero_crossing(cell, direction="edge_detection", name="cell")

    @classmethod
    def fit_from_data(cls, input_data, output_data, input_array, interpolation="linear", extrapolation="clip",
                      method="lbfgs", **options) -> "LookupTable1d":
        """A table on breakpoints `input_array` whose values fit (input_data, output_data) in least squares.

        `method` is "lbfgs" (SciPy L-BFGS-B on JAX gradients) or "adam" (optax); other keyword
        arguments go to `fit_lookup_table_1d` (e.g. `regularization`, `steps`, `learning_rate`) or to
        the block (`name`, `dtype`).
        """
        from .lookup_table_fitting import fit_lookup_table_1d

        block_kwargs = {k: options.pop(k) for k in ("name", "ui_id", "dtype") if k in options}
        values = fit_lookup_table_1d(input_data, output_data, input_array, interpolation=interpolation,
                                     extrapolation=extrapolation, method=method, **options)
        return cls(input_array, values, interpolation, extrapolation=extrapolation, **block_kwargs)


class _GridTable(LeafSystem):
    def _declare_grid(self, names: Sequence[str], axes, table, interpolation, extrapolation) -> tuple:
        _check_choice(self, "interpolation", interpolation, INTERPOLATIONS_GRID)
        _check_choice(self, "extrapolation", extrapolation, EXTRAPOLATIONS)
        axes = tuple(_check_axis(self, name, axis) for name, axis in zip(names, axes))
        table = np.asarray(resolve(table), dtype=float)
        expected = tuple(a.size for a in axes)
        if table.shape != expected:
            raise _error(self, f"the output table has shape {table.shape}; the breakpoints need {expected}")
        self.declare_static_parameters(interpolation=interpolation, extrapolation=extrapolation)
        self._interpolation, self._extrapolation = interpolation, extrapolation
        return axes, table

    def _declare_cell_event(self, point_of) -> None:
        if self._interpolation == "linear":
            return

        def cell(t, s, *inputs, **params):
            axes, point = point_of(inputs, params)
            code = 0.0
            for k, axis in enumerate(axes):
                p = jnp.clip(jnp.asarray(point[k], float), axis[0], axis[-1])
                i, frac = _segment(axis, p)
                code = code * (axis.shape[0] + 1) + i + _upper_node(frac, self._interpolation)
            return _cell_guard(code)

        self.declare_zero_crossing(cell, direction="edge_detection", name="cell")


@block_info(
    category="tables",
    summary="2-D lookup table z = f(x, y) on a rectangular grid.",
    description=(
        "Bilinear ('linear'), nearest-node or flat interpolation of output_table_array[i, j] given at "
        "(input_x_array[i], input_y_array[j]), as scipy.interpolate.RegularGridInterpolator. x and y may be "
        "arrays of the same shape (evaluated elementwise). Breakpoints and table are dynamic parameters."
    ),
    parameters={
        "input_x_array": "Breakpoints along x (strictly increasing).",
        "input_y_array": "Breakpoints along y (strictly increasing).",
        "output_table_array": "Table of shape (len(input_x_array), len(input_y_array)).",
        "interpolation": ParamDoc("Interpolation between nodes.", choices=INTERPOLATIONS_GRID),
        "extrapolation": _EXTRAPOLATION_DOC,
        "dtype": _DTYPE_DOC,
    },
    inputs=[PortDoc("in_0", "Coordinate x."), PortDoc("in_1", "Coordinate y.")],
    outputs=[PortDoc("out_0", "Table value at (x, y).", shape="shape of x")],
    example="LookupTable2d([0.0, 1.0], [0.0, 1.0, 2.0], [[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]])",
    example_args={"input_x_array": [0.0, 1.0], "input_y_array": [0.0, 1.0, 2.0],
                  "output_table_array": [[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]]},
)
class LookupTable2d(_GridTable):
    def __init__(self, input_x_array, input_y_array, output_table_array, interpolation="linear",
                 extrapolation="clip", dtype=None, **kwargs):
        super().__init__(**kwargs)
        (x, y), table = self._declare_grid(("input_x_array", "input_y_array"), (input_x_array, input_y_array),
                                           output_table_array, interpolation, extrapolation)
        self.declare_dynamic_parameter("input_x_array", x)
        self.declare_dynamic_parameter("input_y_array", y)
        self.declare_dynamic_parameter("output_table_array", table)
        self.declare_input_port()
        self.declare_input_port()

        def evaluate(t, s, u, v, input_x_array, input_y_array, output_table_array):
            u, v = jnp.broadcast_arrays(jnp.asarray(u, float), jnp.asarray(v, float))
            f = lambda a, b: interpolate_grid((input_x_array, input_y_array), output_table_array, (a, b),
                                              interpolation, extrapolation)
            for _ in range(u.ndim):
                f = jax.vmap(f)
            return _cast(f(u, v), dtype)

        self.declare_output_port(evaluate, requires_inputs=True)
        self._declare_cell_event(lambda inputs, p: ((p["input_x_array"], p["input_y_array"]),
                                                    jnp.broadcast_arrays(*(jnp.asarray(i, float) for i in inputs))))


@block_info(
    category="tables",
    summary="N-D lookup table on a rectangular grid; the input is the (N,) point.",
    description=(
        "Multilinear ('linear'), nearest-node or flat interpolation of output_array (shape "
        "(len(a) for a in grid_axes)) at the input point, as scipy.interpolate.RegularGridInterpolator. The "
        "grid axes are static; the table is a dynamic parameter."
    ),
    parameters={
        "grid_axes": "Sequence of N 1-D breakpoint arrays (each strictly increasing).",
        "output_array": "Table of shape (len(grid_axes[0]), ..., len(grid_axes[N-1])).",
        "interpolation": ParamDoc("Interpolation between nodes.", choices=INTERPOLATIONS_GRID),
        "extrapolation": _EXTRAPOLATION_DOC,
        "dtype": _DTYPE_DOC,
    },
    inputs=[PortDoc("in_0", "Point (N,).", shape="(N,)")],
    outputs=[PortDoc("out_0", "Table value at the point.", shape="()")],
    example="LookupTableND([[0.0, 1.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 2.0]])",
    example_args={"grid_axes": [[0.0, 1.0], [0.0, 1.0]], "output_array": [[0.0, 1.0], [1.0, 2.0]]},
)
class LookupTableND(_GridTable):
    def __init__(self, grid_axes, output_array, interpolation="linear", extrapolation="clip", dtype=None, **kwargs):
        super().__init__(**kwargs)
        grid_axes = list(resolve(grid_axes))
        names = [f"grid_axes[{k}]" for k in range(len(grid_axes))]
        axes, table = self._declare_grid(names, grid_axes, output_array, interpolation, extrapolation)
        self._axes = tuple(jnp.asarray(a) for a in axes)
        self.declare_static_parameter("grid_axes", tuple(axes))
        self.declare_dynamic_parameter("output_array", table)
        self.declare_input_port()
        n = len(axes)

        def evaluate(t, s, point, output_array):
            point = jnp.asarray(point, float)
            if point.shape != (n,):
                raise _error(self, f"the input point has shape {point.shape}; this table needs ({n},)")
            return _cast(interpolate_grid(self._axes, output_array, point, interpolation, extrapolation), dtype)

        self.declare_output_port(evaluate, requires_inputs=True)
        self._declare_cell_event(lambda inputs, p: (self._axes, jnp.asarray(inputs[0], float)))


class PrelookupResult(NamedTuple):
    """Output of `Prelookup`: segment index and fraction of the way through it."""

    index: Any
    fraction: Any


def _prelookup(axis, u, extrapolation):
    uc = jnp.clip(u, axis[0], axis[-1]) if extrapolation == "clip" else u
    i, frac = _segment(axis, uc)
    return PrelookupResult(jax.lax.stop_gradient(i), frac)


@block_info(
    category="tables",
    summary="Finds the breakpoint segment of its input and the fraction through it.",
    description=(
        "Outputs PrelookupResult(index, fraction): input_array[index] <= u <= input_array[index + 1] and "
        "fraction = (u - input_array[index]) / (input_array[index + 1] - input_array[index]). With "
        "extrapolation 'clip' the fraction stays in [0, 1]; with 'linear' it continues past the end segments. "
        "Feed it to InterpolationUsingPrelookup. The fraction is differentiable in u."
    ),
    parameters={
        "input_array": "Breakpoints (1-D, strictly increasing).",
        "extrapolation": ParamDoc("Outside the breakpoints.", choices=("clip", "linear")),
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "PrelookupResult(index, fraction).", shape="NamedTuple of arrays shaped like u")],
    example="Prelookup([0.0, 1.0, 2.0])",
    example_args={"input_array": [0.0, 1.0, 2.0]},
)
class Prelookup(LeafSystem):
    def __init__(self, input_array, extrapolation="clip", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "extrapolation", extrapolation, ("clip", "linear"))
        self.declare_dynamic_parameter("input_array", _check_axis(self, "input_array", input_array))
        self.declare_static_parameter("extrapolation", extrapolation)
        self.declare_input_port()
        self.declare_output_port(
            lambda t, s, u, input_array: _prelookup(input_array, jnp.asarray(u, float), extrapolation),
            requires_inputs=True)
        self.declare_zero_crossing(
            lambda t, s, u, input_array: _cell_guard(_prelookup(input_array, jnp.asarray(u, float), "clip").index),
            direction="edge_detection", name="segment")


@block_info(
    category="tables",
    summary="Interpolates a table at (index, fraction) pairs from Prelookup blocks.",
    description=(
        "One input per table dimension, each a PrelookupResult. 'linear' is multilinear in the fractions "
        "(extrapolating when a fraction is outside [0, 1]); 'nearest' and 'flat' pick a node. Differentiable "
        "in the fractions and in output_array."
    ),
    parameters={
        "output_array": "Table with one axis per input.",
        "interpolation": ParamDoc("Interpolation between nodes.", choices=INTERPOLATIONS_GRID),
    },
    inputs=[PortDoc("in_{i}", "PrelookupResult for table axis i.")],
    outputs=[PortDoc("out_0", "Interpolated value.", shape="shape of the indices")],
    example="InterpolationUsingPrelookup([0.0, 1.0, 4.0])",
    example_args={"output_array": [0.0, 1.0, 4.0]},
)
class InterpolationUsingPrelookup(LeafSystem):
    def __init__(self, output_array, interpolation="linear", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "interpolation", interpolation, INTERPOLATIONS_GRID)
        table = np.asarray(resolve(output_array), dtype=float)
        if table.ndim < 1 or min(table.shape) < 2:
            raise _error(self, f"output_array must have at least 2 values along every axis, got shape {table.shape}")
        self.declare_dynamic_parameter("output_array", table)
        self.declare_static_parameter("interpolation", interpolation)
        for _ in range(table.ndim):
            self.declare_input_port()

        def evaluate(t, s, *lookups, output_array):
            idx = [jnp.asarray(r.index) for r in lookups]
            frac = [jnp.asarray(r.fraction, float) for r in lookups]
            if interpolation == "linear":
                value = 0.0
                for corner in itertools.product((0, 1), repeat=len(idx)):
                    weight = 1.0
                    for c, f in zip(corner, frac):
                        weight = weight * (f if c else 1.0 - f)
                    value = value + weight * output_array[tuple(i + c for i, c in zip(idx, corner))]
                return value
            return output_array[tuple(i + _upper_node(f, interpolation).astype(i.dtype) for i, f in zip(idx, frac))]

        self.declare_output_port(evaluate, requires_inputs=True)


@block_info(
    category="tables",
    summary="Inverse prelookup: where in a monotone table a value lies.",
    description=(
        "For a strictly monotone output_array and input y, outputs PrelookupResult(index, fraction) such that "
        "linear interpolation of output_array at (index, fraction) gives y, i.e. the inverse of the table "
        "expressed in breakpoint coordinates. extrapolation 'clip' keeps the fraction in [0, 1]."
    ),
    parameters={
        "output_array": "Strictly increasing or strictly decreasing table values.",
        "extrapolation": ParamDoc("Outside the table's range.", choices=("clip", "linear")),
    },
    inputs=[PortDoc("in_0", "Value y.")],
    outputs=[PortDoc("out_0", "PrelookupResult(index, fraction).", shape="NamedTuple of arrays shaped like y")],
    example="PrelookupInverse([0.0, 1.0, 4.0])",
    example_args={"output_array": [0.0, 1.0, 4.0]},
)
class PrelookupInverse(LeafSystem):
    def __init__(self, output_array, extrapolation="clip", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "extrapolation", extrapolation, ("clip", "linear"))
        values = np.asarray(resolve(output_array), dtype=float)
        if values.ndim != 1 or values.size < 2:
            raise _error(self, f"output_array must be a 1-D array of at least 2 values, got shape {values.shape}")
        steps = np.diff(values)
        if not (np.all(steps > 0) or np.all(steps < 0)):
            raise _error(self, "output_array must be strictly monotone (increasing or decreasing) to be inverted")
        decreasing = bool(steps[0] < 0)
        self.declare_dynamic_parameter("output_array", values)
        self.declare_static_parameter("extrapolation", extrapolation)
        n = values.size
        self.declare_input_port()

        def evaluate(t, s, y, output_array):
            y = jnp.asarray(y, float)
            if decreasing:  # search the reversed (increasing) table, then map the segment back
                r = _prelookup(output_array[::-1], y, extrapolation)
                return PrelookupResult(n - 2 - r.index, 1.0 - r.fraction)
            return _prelookup(output_array, y, extrapolation)

        self.declare_output_port(evaluate, requires_inputs=True)


@block_info(
    category="tables",
    summary="Index of the breakpoint interval holding its input.",
    description=(
        "y = k with xp[k] <= u < xp[k + 1], clipped to [0, len(xp) - 2]. mode 'binary' searches by bisection, "
        "'linear' by counting; both give the same index. The output is an integer (no gradient); each change "
        "is a zero crossing."
    ),
    parameters={
        "xp": "Breakpoints (1-D, strictly increasing).",
        "mode": ParamDoc("Search algorithm.", choices=("binary", "linear")),
    },
    inputs=[PortDoc("in_0", "Signal u.")],
    outputs=[PortDoc("out_0", "Interval index (int).", shape="shape of u")],
    differentiable=False,
    example="TableSearch([0.0, 1.0, 2.0])",
    example_args={"xp": [0.0, 1.0, 2.0]},
)
class TableSearch(LeafSystem):
    def __init__(self, xp, mode="binary", **kwargs):
        super().__init__(**kwargs)
        _check_choice(self, "mode", mode, ("binary", "linear"))
        self.declare_dynamic_parameter("xp", _check_axis(self, "xp", xp))
        self.declare_static_parameter("mode", mode)
        self.declare_input_port()

        def search(t, s, u, xp):
            u = jax.lax.stop_gradient(jnp.asarray(u, float))
            if mode == "binary":
                k = jnp.searchsorted(xp, u, side="right") - 1
            else:
                k = jnp.sum(u[..., None] >= xp, axis=-1) - 1
            return jnp.clip(k, 0, xp.shape[0] - 2)

        self.declare_output_port(search, requires_inputs=True)
        self.declare_zero_crossing(lambda t, s, u, xp: _cell_guard(search(t, s, u, xp)),
                                   direction="edge_detection", name="interval")


from .lookup_table_fitting import (  # noqa: E402  (re-exported; the fitting module uses the kernels above)
    fit_lookup_table_1d,
    fit_lookup_table_2d,
    fit_lookup_table_nd,
    fit_table_1d_with_grid,
    fit_table_2d,
    fit_table_nd,
)

__all__ += ["fit_lookup_table_1d", "fit_lookup_table_2d", "fit_lookup_table_nd", "fit_table_1d_with_grid",
            "fit_table_2d", "fit_table_nd"]
