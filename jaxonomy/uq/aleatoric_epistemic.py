"""Aleatoric/epistemic splits, variance decomposition, conditional Monte Carlo, importance sampling,
risk measures.

Aleatoric uncertainty is variability (a new draw each time the system
runs); epistemic uncertainty is lack of knowledge (one fixed but unknown
value). Every distribution carries its `kind`; these functions group by it.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import numpy as np

from ._evaluate import sample_size
from ._unit import check_dists, check_n
from .distributions import as_key
from .sampling import sample_parameters

__all__ = [
    "split_distributions_by_kind", "monte_carlo_with_kinds", "mean_and_variance_by_kind", "decompose_variance",
    "decompose_variance_sobol", "conditional_monte_carlo", "importance_sample", "quantile_summary",
    "value_at_risk", "conditional_value_at_risk", "vmap_qoi",
]

KINDS = ("aleatoric", "epistemic")


def _callable(fn: Any, who: str, name: str) -> None:
    if not callable(fn):
        raise ValueError(f"{who}: {name} must be callable (a function of the sample dict), got {type(fn).__name__}")


def split_distributions_by_kind(d: dict) -> dict:
    """`{"aleatoric": {name: dist}, "epistemic": {name: dist}}` by each distribution's `kind`."""
    d = check_dists(d, "split_distributions_by_kind")
    return {kind: {n: x for n, x in d.items() if x.kind == kind} for kind in KINDS}


def monte_carlo_with_kinds(d: dict, n: int, key: Any) -> tuple[dict, dict]:
    """`(samples, kind_labels)`: IID draws of every distribution and `{name: kind}`."""
    d = check_dists(d, "monte_carlo_with_kinds")
    return sample_parameters(d, n, key), {name: x.kind for name, x in d.items()}


def _labels(samples: dict, kind_labels: dict, who: str) -> None:
    for name in samples:
        if kind_labels.get(name) not in KINDS:
            raise ValueError(f"{who}: kind_labels['{name}'] must be 'aleatoric' or 'epistemic', "
                             f"got {kind_labels.get(name)!r}")


def mean_and_variance_by_kind(samples: dict, labels: dict) -> dict:
    """`{kind: {"mean": {name: mean}, "var": {name: variance}}}` of the parameter samples, grouped by kind."""
    _labels(samples, labels, "mean_and_variance_by_kind")
    out = {kind: {"mean": {}, "var": {}} for kind in KINDS}
    for name, v in samples.items():
        v = np.asarray(v, dtype=float)
        out[labels[name]]["mean"][name] = v.mean(axis=0)
        out[labels[name]]["var"][name] = v.var(axis=0)
    return out


def _design(samples: dict, names: list, n: int) -> np.ndarray:
    """Columns [x, x^2] of each named parameter (joint ones: each component), centred."""
    cols = []
    for name in names:
        v = np.asarray(samples[name], dtype=float).reshape(n, -1)
        cols += [v, v ** 2]
    x = np.concatenate(cols, axis=1) if cols else np.zeros((n, 0))
    return x - x.mean(axis=0)


def decompose_variance(qoi_samples: Any, parameter_samples: dict, kind_labels: dict) -> dict:
    """Split Var(Y) of plain Monte Carlo samples into the parts explained by each kind's parameters.

    `var_aleatoric` (`var_epistemic`) is the variance of the least-squares fit of Y on a quadratic
    in the aleatoric (epistemic) parameters alone, an estimate of Var(E[Y | that kind]), exact for
    outputs additive in the two groups and at most quadratic in each parameter. `residual` =
    var_total - var_aleatoric - var_epistemic (interactions, higher-order terms). For the general case
    use `decompose_variance_sobol`, which needs a QoI function instead of given samples."""
    who = "decompose_variance"
    y = np.asarray(qoi_samples, dtype=float)
    n = sample_size(parameter_samples, who)
    if y.shape != (n,):
        raise ValueError(f"{who}: qoi_samples must have shape ({n},) like the parameter samples, got {y.shape}")
    _labels(parameter_samples, kind_labels, who)
    yc = y - y.mean()
    total = float(np.var(y))
    parts = {}
    for kind in KINDS:
        x = _design(parameter_samples, [k for k in parameter_samples if kind_labels[k] == kind], n)
        if x.shape[1] == 0:
            parts[kind] = 0.0
            continue
        coef, *_ = np.linalg.lstsq(x, yc, rcond=None)
        parts[kind] = float(np.var(x @ coef))
    return {"var_total": total, "var_aleatoric": parts["aleatoric"], "var_epistemic": parts["epistemic"],
            "residual": total - parts["aleatoric"] - parts["epistemic"]}


def decompose_variance_sobol(qoi_fn: Callable, aleatoric_dists: dict, epistemic_dists: dict,
                             n_samples: int = 1024, key: Any = None) -> dict:
    """Group Sobol indices of the two kinds: `var_aleatoric` = Var(E[Y | aleatoric]) and `var_epistemic`
    = Var(E[Y | epistemic]) by Jansen's first-order estimator over Saltelli matrices (4 N evaluations
    of `qoi_fn(sample_dict) -> (N,)`), `interaction` the rest of `var_total`."""
    who = "decompose_variance_sobol"
    _callable(qoi_fn, who, "qoi_fn")
    al = check_dists(aleatoric_dists, who) if aleatoric_dists else {}
    ep = check_dists(epistemic_dists, who) if epistemic_dists else {}
    if not al and not ep:
        raise ValueError(f"{who}: give at least one distribution in aleatoric_dists or epistemic_dists")
    if set(al) & set(ep):
        raise ValueError(f"{who}: {sorted(set(al) & set(ep))} appear in both aleatoric_dists and epistemic_dists")
    n = check_n(n_samples, who, "n_samples", minimum=2)
    both = {**al, **ep}
    k_a, k_b = jax.random.split(as_key(key, f"{who}: key"))
    a, b = sample_parameters(both, n, k_a), sample_parameters(both, n, k_b)

    def f(s):
        y = np.asarray(qoi_fn(s), dtype=float)
        if y.shape != (n,):
            raise ValueError(f"{who}: qoi_fn must return shape ({n},), got {y.shape}")
        return y

    y_a, y_b = f(a), f(b)
    var = float(np.var(np.concatenate([y_a, y_b])))
    parts = {}
    for kind, group in (("aleatoric", al), ("epistemic", ep)):
        if not group:
            parts[kind] = 0.0
            continue
        # A with the group's columns from B: f(B) and f(AB_g) share only the group, so their
        # half mean squared difference is the variance left when the group is fixed (Jansen).
        y_ab = f({**a, **{k: b[k] for k in group}})
        parts[kind] = var - 0.5 * float(np.mean((y_b - y_ab) ** 2))
    return {"var_total": var, "var_aleatoric": parts["aleatoric"], "var_epistemic": parts["epistemic"],
            "interaction": var - parts["aleatoric"] - parts["epistemic"]}


def conditional_monte_carlo(qoi_fn: Callable, dists: dict, condition_fn: Callable, n_samples: int,
                            key: Any = None) -> tuple[dict, np.ndarray]:
    """`(filtered_samples, filtered_qoi)`: IID draws kept where `condition_fn(sample_dict)` (a boolean (N,)
    array) holds, and `qoi_fn` on them; sample statistics of `filtered_qoi` estimate E[Y | condition]."""
    who = "conditional_monte_carlo"
    _callable(qoi_fn, who, "qoi_fn")
    _callable(condition_fn, who, "condition_fn")
    dists = check_dists(dists, who)
    n = check_n(n_samples, who, "n_samples")
    samples = sample_parameters(dists, n, as_key(key, f"{who}: key"))
    mask = np.asarray(condition_fn(samples))
    if mask.shape != (n,) or mask.dtype != bool:
        raise ValueError(f"{who}: condition_fn must return a boolean array of shape ({n},), got "
                         f"{mask.dtype} {mask.shape}")
    kept = {k: v[mask] for k, v in samples.items()}
    y = np.asarray(qoi_fn(kept), dtype=float) if mask.any() else np.zeros(0)
    if y.shape != (int(mask.sum()),):
        raise ValueError(f"{who}: qoi_fn must return one value per kept sample ({int(mask.sum())}), got {y.shape}")
    return kept, y


def _log_density(d, x):
    return d.log_pdf(x) if hasattr(d, "log_pdf") else d.log_pmf(x)


def importance_sample(qoi_fn: Callable, target_dists: dict, proposal_dists: dict, n_samples: int,
                      key: Any = None) -> tuple[dict, np.ndarray, np.ndarray]:
    """`(samples, weights, qoi)`: IID draws from the proposal, the likelihood ratios
    weights = p_target / p_proposal (unnormalised: E_target[Y] ~ mean(weights * qoi)) and `qoi_fn` on the
    draws. Target and proposal need the same parameter names; the proposal's support must cover the
    target's (a draw where the proposal density is zero cannot happen; a zero target density gives weight 0)."""
    who = "importance_sample"
    _callable(qoi_fn, who, "qoi_fn")
    target = check_dists(target_dists, who)
    proposal = check_dists(proposal_dists, who)
    if set(target) != set(proposal):
        raise ValueError(f"{who}: target_dists and proposal_dists must name the same parameters; "
                         f"got {sorted(target)} and {sorted(proposal)}")
    n = check_n(n_samples, who, "n_samples")
    samples = sample_parameters(proposal, n, as_key(key, f"{who}: key"))
    log_w = np.zeros(n)
    for name, x in samples.items():
        log_w += np.asarray(_log_density(target[name], x)) - np.asarray(_log_density(proposal[name], x))
    y = np.asarray(qoi_fn(samples), dtype=float)
    if y.shape != (n,):
        raise ValueError(f"{who}: qoi_fn must return shape ({n},), got {y.shape}")
    return samples, np.exp(log_w), y


def _values(samples: Any, who: str) -> np.ndarray:
    x = np.asarray(samples, dtype=float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"{who}: samples must be a non-empty array of finite numbers")
    return x


def _alpha(alpha: Any, who: str) -> float:
    if not 0.0 < float(alpha) < 1.0:
        raise ValueError(f"{who}: alpha must be in (0, 1), got {alpha!r}")
    return float(alpha)


def quantile_summary(samples: Any, quantiles: tuple = (0.05, 0.5, 0.95)) -> dict:
    """`{"q05": ..., "q50": ..., "q95": ..., "mean": ..., "std": ...}` (keys `q` + the percent, two digits)."""
    x = _values(samples, "quantile_summary")
    out = {}
    for q in quantiles:
        if not 0.0 <= float(q) <= 1.0:
            raise ValueError(f"quantile_summary: quantiles must be in [0, 1], got {q!r}")
        out[f"q{round(100 * float(q)):02d}"] = float(np.quantile(x, q))
    out["mean"], out["std"] = float(x.mean()), float(x.std())
    return out


def value_at_risk(samples: Any, alpha: float = 0.05) -> float:
    """The level exceeded with probability `alpha`: the (1 - alpha) quantile of the samples (losses:
    larger is worse)."""
    return float(np.quantile(_values(samples, "value_at_risk"), 1.0 - _alpha(alpha, "value_at_risk")))


def conditional_value_at_risk(samples: Any, alpha: float = 0.05) -> float:
    """Expected shortfall: the mean of the samples at or above `value_at_risk(samples, alpha)`."""
    x = _values(samples, "conditional_value_at_risk")
    var = float(np.quantile(x, 1.0 - _alpha(alpha, "conditional_value_at_risk")))
    return float(x[x >= var].mean())


def vmap_qoi(qoi_fn: Callable, in_axes: Any = 0) -> Callable:
    """`jax.vmap(qoi_fn, in_axes)`: a QoI of one parameter set applied to a batch of them."""
    if not callable(qoi_fn):
        raise ValueError(f"vmap_qoi: qoi_fn must be callable, got {type(qoi_fn).__name__}")
    return jax.vmap(qoi_fn, in_axes=in_axes)
