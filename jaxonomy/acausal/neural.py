"""Hybrid physics + learned models: a neural correction added to the differential rows of a
compiled acausal model.

```python
block = AcausalCompiler(ev, ad)(name="rc")
hybrid = add_neural_correction(block, rows=["c1_V"], hidden=(8,), key=0)
# hybrid's parameters: rc's (r1_R, c1_C, ...) plus nn_W0, nn_b0, nn_W1, nn_b1
```

`NeuralDAEBlock` is an `AcausalSystem` whose right-hand side is the model's plus
`scale * correction(x_d, nn_params)` on the chosen differential rows, `x_d` being the
differential states. The weights are ordinary dynamic parameters, so `jax.grad` of a
simulation loss (with `SimulatorOptions(enable_autodiff=True)`) trains them and a new value
does not recompile. `add_neural_correction` builds a tanh MLP whose last layer starts at zero:
the hybrid model starts out identical to the physical one.
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .errors import AcausalModelError
from .system import AcausalSystem

__all__ = ["NeuralDAEBlock", "add_neural_correction", "mlp_correction"]


class _CorrectedModel:
    """The generated model with `scale * correction` added to some differential rows."""

    def __init__(self, model: Any, correction: Callable, nn_params: dict, rows: list[int], scale: float) -> None:
        self.__dict__.update(copy.copy(model.__dict__))
        self.base = model
        self.nn_names = sorted(nn_params)
        self.params = list(model.params) + [(k, np.asarray(nn_params[k], dtype=float)) for k in self.nn_names]
        rows_arr = jnp.asarray(rows, dtype=jnp.int32)
        n_ode = model.n_ode
        base_fn = model.fn
        # A scaled model (scale=True) integrates z / d: the correction sees the physical differential
        # states d * z and its physical derivative is divided by d on its rows (powers of two: exact).
        d = getattr(model, "state_scale", None)
        d_in = jnp.asarray(d[:n_ode]) if d is not None else None
        d_out = jnp.asarray(d[np.asarray(rows, dtype=int)]) if d is not None else None

        def fn(t, z, p, u):
            rhs, outs, ics = base_fn(t, z, p, u)
            theta = {k: p[k] for k in self.nn_names}
            x_d = z[:n_ode] if d_in is None else z[:n_ode] * d_in
            corr = jnp.reshape(jnp.asarray(correction(x_d, theta), dtype=jnp.float64), (len(rows),))
            if d_out is not None:
                corr = corr / d_out
            return rhs.at[rows_arr].add(scale * corr), outs, ics

        self.fn = fn

    def consistent_initial_state(self, params: dict | None = None, warn: bool = True) -> np.ndarray:
        """The physical model's (the correction changes derivatives only, not the initial equations)."""
        physical = {k: v for k, v in (params or {}).items() if k not in self.nn_names}
        return self.base.consistent_initial_state(physical, warn=warn)


class NeuralDAEBlock(AcausalSystem):
    """`NeuralDAEBlock(system, correction, nn_params, rows, scale=1.0, name=None)`: the acausal
    `system` with `scale * correction(x_d, theta)` added to the derivative of each state named in
    `rows` (differential states only). `correction` maps the differential states and the dict
    `theta` of `nn_params` (their names become dynamic parameters) to a vector of `len(rows)`.
    Both are physical also for a block compiled with `scale=True` (the hybrid then integrates
    the scaled state as that block does: `state_scale` is the same)."""

    def __init__(self, system: AcausalSystem, correction: Callable, nn_params: dict, rows: Sequence[str],
                 scale: float = 1.0, name: str | None = None) -> None:
        if not isinstance(system, AcausalSystem):
            raise AcausalModelError(f"NeuralDAEBlock: system must be an AcausalSystem, got {type(system).__name__}")
        model = system._model
        layout = system.continuous_state_layout()
        differential = [n for n, kind in layout if kind == "differential"]
        rows = list(rows)
        if not rows:
            raise AcausalModelError(f"NeuralDAEBlock: give the differential states to correct, from {differential}")
        for r in rows:
            if r not in differential:
                raise AcausalModelError(
                    f"NeuralDAEBlock: '{r}' is not a differential state of '{system.name}'; choose from {differential}")
        clash = sorted(set(nn_params) & {n for n, _ in model.params})
        if clash:
            raise AcausalModelError(f"NeuralDAEBlock: the network parameters {clash} clash with component parameters")
        self.rows = rows
        self.correction = correction
        corrected = _CorrectedModel(model, correction, dict(nn_params), [model.z_names.index(r) for r in rows],
                                    float(scale))
        super().__init__(corrected, np.asarray(system.z0), name=name or f"{system.name}_hybrid")


def mlp_correction(n_in: int, n_out: int, hidden: Sequence[int] = (16,), key: int = 0,
                   activation: Callable = jnp.tanh, prefix: str = "nn") -> tuple[Callable, dict]:
    """A multilayer perceptron `(correction, params)`: layers `f"{prefix}_W{k}"`, `f"{prefix}_b{k}"`
    (Glorot-uniform weights, zero biases, the last layer all zero), `activation` between them."""
    sizes = [int(n_in), *[int(h) for h in hidden], int(n_out)]
    if any(s < 1 for s in sizes):
        raise AcausalModelError(f"mlp_correction: layer sizes must be positive, got {sizes}")
    keys = jax.random.split(jax.random.PRNGKey(key), len(sizes) - 1)
    params = {}
    for k, (a, b) in enumerate(zip(sizes, sizes[1:])):
        last = k == len(sizes) - 2
        lim = np.sqrt(6.0 / (a + b))
        w = np.zeros((b, a)) if last else np.asarray(jax.random.uniform(keys[k], (b, a), minval=-lim, maxval=lim))
        params[f"{prefix}_W{k}"] = w
        params[f"{prefix}_b{k}"] = np.zeros(b)
    n_layers = len(sizes) - 1

    def correction(x, theta):
        h = x
        for k in range(n_layers):
            h = theta[f"{prefix}_W{k}"] @ h + theta[f"{prefix}_b{k}"]
            if k < n_layers - 1:
                h = activation(h)
        return h

    return correction, params


def add_neural_correction(system: AcausalSystem, rows: Sequence[str] | None = None, hidden: Sequence[int] = (16,),
                          key: int = 0, scale: float = 1.0, activation: Callable = jnp.tanh,
                          name: str | None = None) -> NeuralDAEBlock:
    """`system` plus an MLP correction (inputs: the differential states; outputs: one per row of
    `rows`, default every differential state) that starts at zero. See `NeuralDAEBlock`."""
    differential = [n for n, kind in system.continuous_state_layout() if kind == "differential"]
    rows = list(rows) if rows is not None else differential
    correction, params = mlp_correction(len(differential), len(rows), hidden, key, activation)
    return NeuralDAEBlock(system, correction, params, rows, scale, name)
