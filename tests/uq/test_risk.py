"""Aleatoric/epistemic splits, variance decomposition, conditional MC, importance sampling, risk measures,
plots; against analytic values and scipy.stats."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxonomy.uq import (Exponential, Normal, Uniform, conditional_monte_carlo, conditional_value_at_risk,
                         decompose_variance, decompose_variance_sobol, importance_sample, mean_and_variance_by_kind,
                         monte_carlo_with_kinds, plot_indices, plot_percentile_bands, quantile_summary,
                         split_distributions_by_kind, value_at_risk, vmap_qoi)
from jaxonomy.uq.propagation import PropagationResult

DISTS = {"a": Normal(0.0, 1.0), "e": Uniform(-1.0, 1.0, kind="epistemic"), "b": Normal(2.0, 0.5)}


def test_split_and_kinds():
    split = split_distributions_by_kind(DISTS)
    assert set(split["aleatoric"]) == {"a", "b"} and set(split["epistemic"]) == {"e"}
    samples, labels = monte_carlo_with_kinds(DISTS, 20000, 0)
    assert labels == {"a": "aleatoric", "e": "epistemic", "b": "aleatoric"}
    mv = mean_and_variance_by_kind(samples, labels)
    assert abs(mv["epistemic"]["var"]["e"] - 1 / 3) < 0.02 and abs(mv["aleatoric"]["mean"]["b"] - 2.0) < 0.02


def test_decompose_variance_of_an_additive_model():
    # y = 2 a + 3 e + b^2: Var = 4 + 3 + Var(b^2) with b ~ N(2, 0.5): Var(b^2) = 4 mu^2 s^2 + 2 s^4.
    samples, labels = monte_carlo_with_kinds(DISTS, 20000, 1)
    y = 2 * samples["a"] + 3 * samples["e"] + samples["b"] ** 2
    out = decompose_variance(y, samples, labels)
    v_al, v_ep = 4.0 + 4 * 4 * 0.25 + 2 * 0.5 ** 4, 3.0
    assert abs(out["var_aleatoric"] / v_al - 1) < 0.05 and abs(out["var_epistemic"] / v_ep - 1) < 0.05
    assert abs(out["residual"]) < 0.05 * out["var_total"]


def test_decompose_variance_sobol_with_an_interaction():
    # y = a + e + a e with a ~ N(0, 1), e ~ U(-1, 1): V_a = 1, V_e = 1/3, V_ae = 1/3.
    al, ep = {"a": Normal(0.0, 1.0)}, {"e": Uniform(-1.0, 1.0, kind="epistemic")}
    out = decompose_variance_sobol(lambda s: s["a"] + s["e"] + s["a"] * s["e"], al, ep, n_samples=40000, key=0)
    assert abs(out["var_total"] - 5 / 3) < 0.05
    assert abs(out["var_aleatoric"] - 1.0) < 0.05 and abs(out["var_epistemic"] - 1 / 3) < 0.05
    assert abs(out["interaction"] - 1 / 3) < 0.06


def test_conditional_and_importance_sampling():
    d = {"x": Normal(0.0, 1.0)}
    kept, y = conditional_monte_carlo(lambda s: s["x"], d, lambda s: s["x"] > 1.0, 100000, key=0)
    # E[X | X > 1] = pdf(1) / (1 - cdf(1)) for a standard normal.
    ref = scipy.stats.norm.pdf(1.0) / scipy.stats.norm.sf(1.0)
    assert abs(y.mean() - ref) < 0.01 and np.all(kept["x"] > 1.0)
    # P(X > 4) = 3.17e-5 from a proposal centred on the tail.
    s, w, q = importance_sample(lambda s: (s["x"] > 4.0).astype(float), d, {"x": Normal(4.5, 1.0)}, 20000, key=1)
    assert abs(np.mean(w * q) / scipy.stats.norm.sf(4.0) - 1) < 0.05


def test_risk_measures_against_scipy():
    x = np.asarray(Normal(0.0, 1.0).sample(0, (400000,)))
    assert abs(value_at_risk(x, 0.05) - scipy.stats.norm.ppf(0.95)) < 0.01
    assert abs(conditional_value_at_risk(x, 0.05) - scipy.stats.norm.pdf(scipy.stats.norm.ppf(0.95)) / 0.05) < 0.01
    e = np.asarray(Exponential(1.0).sample(1, (400000,)))
    summary = quantile_summary(e)
    assert set(summary) == {"q05", "q50", "q95", "mean", "std"}
    assert abs(summary["q50"] - np.log(2)) < 0.01 and abs(summary["q95"] - np.log(20)) < 0.02
    assert abs(summary["mean"] - 1) < 0.01 and abs(summary["std"] - 1) < 0.01
    assert vmap_qoi(lambda p: p[0] * p[1])(jnp.array([[1.0, 2.0], [3.0, 4.0]])).tolist() == [2.0, 12.0]


def test_plots_are_small_pngs(tmp_path):
    t = np.linspace(0, 1, 21)
    res = PropagationResult(time=t, mean={"x": np.sin(t)}, std={"x": 0.1 + 0 * t},
                            percentiles={"x": np.stack([np.sin(t) - 0.2, np.sin(t), np.sin(t) + 0.2])},
                            percentile_levels=(5.0, 50.0, 95.0), n_samples=10, n_failed=0, failures={},
                            samples={}, exact_percentiles=True, n_chunks=1)
    png = plot_percentile_bands(res, "x", path=tmp_path / "band.png")
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 60000 and (tmp_path / "band.png").read_bytes() == png
    idx = {"k": {"first_order": 0.6, "total_order": 0.7, "first_order_ci": (0.5, 0.7), "total_order_ci": (0.6, 0.8)},
           "c": {"first_order": 0.2, "total_order": 0.3, "first_order_ci": (0.1, 0.3), "total_order_ci": (0.2, 0.4)}}
    assert plot_indices(idx)[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="signal 'y' is not in the result"):
        plot_percentile_bands(res, "y")
    with pytest.raises(ValueError, match="'mu_star' is missing"):
        plot_indices(idx, keys=("mu_star",))


@pytest.mark.parametrize("call, message", [
    (lambda: value_at_risk([1.0, 2.0], alpha=1.5), r"value_at_risk: alpha must be in \(0, 1\)"),
    (lambda: conditional_value_at_risk([], 0.1), "samples must be a non-empty array"),
    (lambda: quantile_summary([1.0], quantiles=(2.0,)), r"quantiles must be in \[0, 1\]"),
    (lambda: decompose_variance(np.ones(3), {"a": np.ones(3)}, {"a": "vague"}), r"kind_labels\['a'\]"),
    (lambda: decompose_variance(np.ones(2), {"a": np.ones(3)}, {"a": "aleatoric"}), r"shape \(3,\)"),
    (lambda: decompose_variance_sobol(lambda s: s["a"], {"a": Normal(0, 1)}, {"a": Normal(0, 1)}), "appear in both"),
    (lambda: importance_sample(lambda s: s["x"], {"x": Normal(0, 1)}, {"y": Normal(0, 1)}, 10), "same parameters"),
    (lambda: conditional_monte_carlo(lambda s: s["x"], {"x": Normal(0, 1)}, lambda s: s["x"], 10),
     "condition_fn must return a boolean array"),
    (lambda: vmap_qoi(3), "qoi_fn must be callable"),
    (lambda: conditional_monte_carlo(lambda s: s["x"], {"x": Normal(0, 1)}, None, 10),
     "conditional_monte_carlo: condition_fn must be callable"),
    (lambda: importance_sample("x", {"x": Normal(0, 1)}, {"x": Normal(0, 2)}, 10),
     "importance_sample: qoi_fn must be callable"),
    (lambda: decompose_variance_sobol(None, {"a": Normal(0, 1)}, {}), "decompose_variance_sobol: qoi_fn must be callable"),
])
def test_risk_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()
