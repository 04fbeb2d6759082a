"""Gradient-based local sensitivities: `jax.jacfwd` through one simulation, the cheap first look.

`local_sensitivities` differentiates a run's output with respect to named
parameters at a nominal point (forward mode, one run with one tangent per
parameter) and scales the derivatives by the parameters' spreads, so that
they compare with one another: `scaled[p] = d output / d p * sigma_p`
(first-order standard deviation contributions; their squares over the sum
are the first-order variance shares of the linearised model).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax.numpy as jnp
import numpy as np

from .distributions import Distribution

__all__ = ["LocalSensitivities", "local_sensitivities"]


@dataclasses.dataclass(frozen=True)
class LocalSensitivities:
    """`value` the output at the nominal point; per parameter path: `gradient[p]` (d output / d p, shaped
    like the output), `scaled[p]` (times the parameter's standard deviation when a distribution gave one,
    else times |nominal|) and `variance_share[p]` of the linearised output (summed over its elements)."""

    value: np.ndarray
    gradient: dict
    scaled: dict
    variance_share: dict


def local_sensitivities(diagram: Any, t_span: Any, nominal: dict, output_fn: Callable | None = None, *,
                        distributions: dict | None = None, options: Any = None,
                        recorded_signals: dict | None = None) -> LocalSensitivities:
    """Forward-mode derivatives of `output_fn(results)` (default: the final continuous state, flattened)
    with respect to the parameters `nominal = {param_path: value}`.

    `distributions` (optional, {param_path: Distribution}) gives each parameter's spread (its standard
    deviation, from `to_scipy().std()`) for `scaled`; `nominal` defaults to their means where a path is
    missing there. Raises `ValueError` for an empty `nominal` or a path not in `distributions`' keys."""
    from ..simulation.runners import simulate_jacfwd

    who = "local_sensitivities"
    nominal = dict(nominal or {})
    distributions = dict(distributions or {})
    for path, d in distributions.items():
        if not isinstance(d, Distribution):
            raise ValueError(f"{who}: distributions['{path}'] must be a jaxonomy.uq distribution")
        nominal.setdefault(path, float(d.to_scipy().mean()))
    if not nominal:
        raise ValueError(f"{who}: nominal must be a non-empty dict {{param_path: value}}")
    params = {p: jnp.asarray(v, dtype=float) for p, v in nominal.items()}

    def context_fn(p):
        return diagram.create_context().with_parameters(dict(p))

    value, jac = simulate_jacfwd(diagram, context_fn, t_span, params, output_fn, options=options,
                                 recorded_signals=recorded_signals, output_from="results", return_value=True)
    value = np.asarray(value)
    gradient = {p: np.asarray(jac[p]) for p in params}
    spread = {p: float(distributions[p].to_scipy().std()) if p in distributions else abs(float(nominal[p]))
              for p in params}
    scaled = {p: gradient[p] * spread[p] for p in params}
    total = sum(float(np.sum(s ** 2)) for s in scaled.values())
    share = {p: (float(np.sum(scaled[p] ** 2)) / total if total > 0 else 0.0) for p in params}
    return LocalSensitivities(value=value, gradient=gradient, scaled=scaled, variance_share=share)
