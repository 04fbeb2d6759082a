"""Fitting lookup-table values to data by gradient-based least squares.

The loss is the mean squared error of the table's interpolant at the data
points, plus an optional smoothness penalty `regularization * mean(second
differences ** 2)` along every axis. Two optimisers:

- `method="lbfgs"`: `scipy.optimize.minimize(method="L-BFGS-B")` on the
  jitted JAX value and gradient (the default; converges to the least-squares
  solution for linear tables, where the problem is quadratic);
- `method="adam"`: `optax.adam(learning_rate)` for `steps` iterations.

```python
values = fit_lookup_table_1d(x, y, breakpoints=np.linspace(0, 1, 11))
table = LookupTable1d(np.linspace(0, 1, 11), values, interpolation="linear")
```
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError

__all__ = [
    "fit_lookup_table_1d",
    "fit_lookup_table_2d",
    "fit_lookup_table_nd",
    "fit_table_1d_with_grid",
    "fit_table_2d",
    "fit_table_nd",
]

METHODS = ("lbfgs", "adam")


def _smoothness(table: jnp.ndarray) -> jnp.ndarray:
    penalty = 0.0
    for axis in range(table.ndim):
        if table.shape[axis] >= 3:
            penalty = penalty + jnp.mean(jnp.diff(table, n=2, axis=axis) ** 2)
    return penalty


def _minimise(loss: Callable, initial: np.ndarray, method: str, steps: int, learning_rate: float,
              tolerance: float) -> np.ndarray:
    if method not in METHODS:
        raise ParameterError(f"table fitting: method={method!r} is not one of {list(METHODS)}")
    shape = initial.shape
    value_and_grad = jax.jit(jax.value_and_grad(lambda flat: loss(jnp.reshape(flat, shape))))
    if method == "lbfgs":
        import scipy.optimize

        def fun(flat):
            value, grad = value_and_grad(jnp.asarray(flat))
            return float(value), np.asarray(grad, dtype=float)

        result = scipy.optimize.minimize(fun, initial.ravel(), jac=True, method="L-BFGS-B",
                                         options={"maxiter": int(steps), "ftol": 1e-15, "gtol": tolerance})
        return np.reshape(result.x, shape)

    import optax

    optimiser = optax.adam(learning_rate)

    def step(carry, _):
        flat, opt_state = carry
        _, grad = value_and_grad(flat)
        updates, opt_state = optimiser.update(grad, opt_state, flat)
        return (optax.apply_updates(flat, updates), opt_state), None

    flat = jnp.asarray(initial.ravel(), float)
    (flat, _), _ = jax.lax.scan(step, (flat, optimiser.init(flat)), None, length=int(steps))
    return np.reshape(np.asarray(flat), shape)


def _check_data(points: np.ndarray, values: np.ndarray, n_dims: int, what: str) -> None:
    if points.shape[0] != values.shape[0]:
        raise ParameterError(f"{what}: {points.shape[0]} input points but {values.shape[0]} output values; "
                             "give one output per input point")
    if points.shape[0] == 0:
        raise ParameterError(f"{what}: no data points to fit")
    if points.ndim != 2 or points.shape[1] != n_dims:
        raise ParameterError(f"{what}: input points must have shape (M, {n_dims}), got {points.shape}")


def fit_lookup_table_nd(points, values, grid_axes: Sequence, interpolation: str = "linear",
                        extrapolation: str = "clip", method: str = "lbfgs", initial_table=None,
                        regularization: float = 0.0, steps: int = 500, learning_rate: float = 0.05,
                        tolerance: float = 1e-12) -> np.ndarray:
    """Table of shape `(len(a) for a in grid_axes)` fitted to `values` (M,) at `points` (M, N).

    Returns the fitted table as a NumPy array. `initial_table` defaults to the
    mean of `values` everywhere. Raises `ParameterError` for mismatched data.
    """
    from .tables import interpolate_grid

    axes = tuple(jnp.asarray(np.asarray(a, dtype=float)) for a in grid_axes)
    points = np.asarray(points, dtype=float)
    values = np.asarray(values, dtype=float)
    _check_data(points, values, len(axes), "fit_lookup_table_nd")
    shape = tuple(a.shape[0] for a in axes)
    initial = np.full(shape, values.mean()) if initial_table is None else np.asarray(initial_table, float)
    pts, target = jnp.asarray(points), jnp.asarray(values)

    def loss(table):
        pred = jax.vmap(lambda p: interpolate_grid(axes, table, p, interpolation, extrapolation))(pts)
        return jnp.mean((pred - target) ** 2) + regularization * _smoothness(table)

    return _minimise(loss, initial, method, steps, learning_rate, tolerance)


def fit_lookup_table_1d(input_data, output_data, breakpoints, interpolation: str = "linear",
                        extrapolation: str = "clip", method: str = "lbfgs", initial_values=None,
                        regularization: float = 0.0, steps: int = 500, learning_rate: float = 0.05,
                        tolerance: float = 1e-12) -> np.ndarray:
    """Values at `breakpoints` whose 1-D interpolant (any of LookupTable1d's interpolations) fits
    (input_data, output_data) in least squares. Returns a NumPy array of len(breakpoints)."""
    from .tables import interpolate_1d

    x = jnp.asarray(np.asarray(breakpoints, dtype=float))
    u = np.asarray(input_data, dtype=float).ravel()
    y = np.asarray(output_data, dtype=float).ravel()
    _check_data(u[:, None], y, 1, "fit_lookup_table_1d")
    initial = np.full(x.shape, y.mean()) if initial_values is None else np.asarray(initial_values, float)
    uu, yy = jnp.asarray(u), jnp.asarray(y)

    def loss(table):
        pred = interpolate_1d(x, table, uu, interpolation, extrapolation)
        return jnp.mean((pred - yy) ** 2) + regularization * _smoothness(table)

    return _minimise(loss, initial, method, steps, learning_rate, tolerance)


def fit_lookup_table_2d(x_data, y_data, z_data, x_breakpoints, y_breakpoints, interpolation: str = "linear",
                        extrapolation: str = "clip", method: str = "lbfgs", initial_table=None,
                        regularization: float = 0.0, steps: int = 500, learning_rate: float = 0.05,
                        tolerance: float = 1e-12) -> np.ndarray:
    """Table of shape (len(x_breakpoints), len(y_breakpoints)) fitted to z_data at (x_data, y_data)."""
    points = np.stack([np.asarray(x_data, float).ravel(), np.asarray(y_data, float).ravel()], axis=1)
    return fit_lookup_table_nd(points, np.asarray(z_data, float).ravel(), (x_breakpoints, y_breakpoints),
                               interpolation=interpolation, extrapolation=extrapolation, method=method,
                               initial_table=initial_table, regularization=regularization, steps=steps,
                               learning_rate=learning_rate, tolerance=tolerance)


def fit_table_1d_with_grid(input_data, output_data, num_breakpoints: int = 10, interpolation: str = "linear",
                           **options) -> tuple[np.ndarray, np.ndarray]:
    """(breakpoints, values): `num_breakpoints` evenly spaced over the data's range, fitted as in
    `fit_lookup_table_1d` (keyword options are passed on)."""
    u = np.asarray(input_data, dtype=float).ravel()
    if int(num_breakpoints) < 2:
        raise ParameterError(f"fit_table_1d_with_grid: num_breakpoints={num_breakpoints!r} must be at least 2")
    if not u.size or u.min() == u.max():
        raise ParameterError("fit_table_1d_with_grid: the input data must span an interval")
    grid = np.linspace(u.min(), u.max(), int(num_breakpoints))
    return grid, fit_lookup_table_1d(u, output_data, grid, interpolation=interpolation, **options)


fit_table_2d = fit_lookup_table_2d
fit_table_nd = fit_lookup_table_nd
