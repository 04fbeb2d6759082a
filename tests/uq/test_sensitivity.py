"""Sobol indices and Morris screening against analytic values (Ishigami, g-function, linear model) and
against SALib's analysis on the same samples."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from SALib.analyze import morris as salib_morris
from SALib.analyze import sobol as salib_sobol

from jaxonomy.uq import (MultivariateNormal, Normal, Poisson, Uniform, morris_sample, morris_screening,
                         saltelli_sample, sobol_indices)
from jaxonomy.uq.sobol import jansen_indices

PI = np.pi
ISHIGAMI = {f"x{i}": Uniform(-PI, PI) for i in (1, 2, 3)}
ISHIGAMI_S1 = {"x1": 0.3139, "x2": 0.4424, "x3": 0.0}
ISHIGAMI_ST = {"x1": 0.5576, "x2": 0.4424, "x3": 0.2437}


def ishigami(s, a=7.0, b=0.1):
    return np.sin(s["x1"]) + a * np.sin(s["x2"]) ** 2 + b * s["x3"] ** 4 * np.sin(s["x1"])


def test_ishigami_analytic_values_from_the_formula():
    # The table above from V_i of the Ishigami function (a=7, b=0.1), so the references are not typed-in guesses.
    a, b = 7.0, 0.1
    v1 = 0.5 * (1 + b * PI ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = b ** 2 * PI ** 8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    assert abs(v1 / v - ISHIGAMI_S1["x1"]) < 1e-4 and abs(v2 / v - ISHIGAMI_S1["x2"]) < 1e-4
    assert abs((v1 + v13) / v - ISHIGAMI_ST["x1"]) < 1e-4 and abs(v13 / v - ISHIGAMI_ST["x3"]) < 1e-4


def test_ishigami_within_0_01_at_2_13_with_sobol_sampling():
    res = sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=2 ** 13, key=1, sampling="sobol")
    for name in ISHIGAMI:
        assert abs(res[name]["first_order"] - ISHIGAMI_S1[name]) < 0.01
        assert abs(res[name]["total_order"] - ISHIGAMI_ST[name]) < 0.01


def test_ishigami_iid_with_bootstrap_intervals():
    res = sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=2 ** 13, key=0, n_bootstrap=300, ci_level=0.99)
    for name in ISHIGAMI:
        for order, ref in (("first_order", ISHIGAMI_S1), ("total_order", ISHIGAMI_ST)):
            lo, hi = res[name][order + "_ci"]
            assert lo <= res[name][order] <= hi and hi - lo < 0.1
            # IID at this N: about 0.01 standard error; 0.04 is four of them.
            assert abs(res[name][order] - ref[name]) < 0.04
            assert lo - 0.01 <= ref[name] <= hi + 0.01


@pytest.mark.parametrize("sampling", ["iid", "sobol"])
def test_beside_salib_on_the_same_samples(sampling):
    n = 2 ** 10
    key = jax.random.PRNGKey(3)
    a, b, ab = saltelli_sample(ISHIGAMI, n, jax.random.split(key)[0], sampling=sampling)
    y_a, y_b = ishigami(a), ishigami(b)
    y_ab = np.stack([ishigami(s) for s in ab])
    # SALib's layout without second order: per row i, A_i, AB_1i .. AB_di, B_i.
    y = np.column_stack([y_a, *y_ab, y_b]).ravel()
    problem = {"num_vars": 3, "names": list(ISHIGAMI), "bounds": [[-PI, PI]] * 3}
    ref = salib_sobol.analyze(problem, y, calc_second_order=False, print_to_console=False, seed=1)
    ours = sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=n, key=key, sampling=sampling)
    first, total = jansen_indices(y_a, y_b, y_ab)
    for i, name in enumerate(ISHIGAMI):
        assert ours[name]["first_order"] == first[i] and ours[name]["total_order"] == total[i]
        # Same estimator (Jansen's total order): equal to rounding.
        assert abs(total[i] - ref["ST"][i]) < 1e-12
        # First order: Jansen against Saltelli 2010, equal up to sampling error (SALib's own interval).
        assert abs(first[i] - ref["S1"][i]) < 2 * ref["S1_conf"][i] + 0.02


def test_fused_and_separate_batches_agree():
    kw = dict(n_samples=256, key=4, n_bootstrap=50)
    fused = sobol_indices(None, None, ISHIGAMI, ishigami, fused=True, **kw)
    calls = []
    separate = sobol_indices(None, None, ISHIGAMI, lambda s: calls.append(1) or ishigami(s), fused=False, **kw)
    assert len(calls) == 5  # A, B and one AB_i per factor
    assert fused == separate


def test_sobol_g_function():
    a = np.array([0.0, 1.0, 4.5, 9.0, 99.0])
    dists = {f"x{i}": Uniform(0.0, 1.0) for i in range(a.size)}

    def g(s):
        return np.prod([(np.abs(4 * s[f"x{i}"] - 2) + a[i]) / (1 + a[i]) for i in range(a.size)], axis=0)

    vi = 1 / (3 * (1 + a) ** 2)
    v = np.prod(1 + vi) - 1
    s1 = vi / v
    st = vi * np.prod(1 + vi) / (1 + vi) / v
    res = sobol_indices(None, None, dists, g, n_samples=2 ** 13, key=2, sampling="sobol")
    for i in range(a.size):
        assert abs(res[f"x{i}"]["first_order"] - s1[i]) < 0.01
        assert abs(res[f"x{i}"]["total_order"] - st[i]) < 0.01


def test_linear_model_variance_decomposition():
    c, sd = np.array([1.0, 2.0, -0.5]), np.array([1.0, 0.5, 2.0])
    dists = {f"p{i}": Normal(1.0, sd[i]) for i in range(3)}
    share = (c * sd) ** 2 / np.sum((c * sd) ** 2)
    res = sobol_indices(None, None, dists, lambda s: sum(c[i] * s[f"p{i}"] for i in range(3)), n_samples=4096,
                        key=0)
    for i in range(3):
        # Additive: first = total = the variance share, and Jansen's total order is exact for each sample here.
        assert abs(res[f"p{i}"]["first_order"] - share[i]) < 0.03
        assert abs(res[f"p{i}"]["total_order"] - share[i]) < 0.03


def test_joint_distribution_is_one_factor():
    dists = {"v": MultivariateNormal([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]]), "k": Normal(0.0, 1.0)}
    res = sobol_indices(None, None, dists, lambda s: s["v"][:, 0] + s["v"][:, 1] + s["k"], n_samples=4096, key=0)
    assert abs(res["v"]["first_order"] - 2 / 3) < 0.04 and abs(res["k"]["total_order"] - 1 / 3) < 0.04


def test_morris_beside_salib_and_on_a_linear_function():
    r, levels = 20, 4
    samples, deltas, perms = morris_sample(ISHIGAMI, r, levels, jax.random.PRNGKey(0))
    assert samples["x1"].shape == (r * 4,) and deltas.shape == (r, 3) and perms.shape == (r, 3)
    assert np.allclose(np.abs(deltas), levels / (2 * (levels - 1)))
    ours = morris_screening(None, None, ISHIGAMI, ishigami, n_trajectories=r, levels=levels,
                            key=jax.random.PRNGKey(0))
    x = np.column_stack([(samples[n] + PI) / (2 * PI) for n in ISHIGAMI])
    problem = {"num_vars": 3, "names": list(ISHIGAMI), "bounds": [[0.0, 1.0]] * 3}
    ref = salib_morris.analyze(problem, x, ishigami(samples), num_levels=levels, print_to_console=False)
    for i, name in enumerate(ISHIGAMI):
        assert abs(ours[name]["mu_star"] - ref["mu_star"][i]) < 1e-12
        assert abs(ours[name]["sigma"] - ref["sigma"][i]) < 1e-12
        assert abs(ours[name]["mu"] - ref["mu"][i]) < 1e-12
    # Ishigami's usual ranking: x1 (with its x3 interaction) and x2 dominate, x3 alone the least.
    assert ours["x3"]["mu_star"] < ours["x1"]["mu_star"]
    lin = {"p": Uniform(0.0, 2.0), "q": Uniform(0.0, 1.0)}
    res = morris_screening(None, None, lin, lambda s: 3 * s["p"] - s["q"], n_trajectories=5, key=1)
    # Effects in the unit cube: the coefficient times the range, sigma zero.
    assert abs(res["p"]["mu_star"] - 6.0) < 1e-12 and abs(res["q"]["mu_star"] - 1.0) < 1e-12
    assert res["p"]["sigma"] < 1e-12 and abs(res["q"]["mu"] + 1.0) < 1e-12
    assert morris_screening(None, None, lin, lambda s: 3 * s["p"] - s["q"], n_trajectories=5, key=1,
                            fused=False) == res


@pytest.mark.parametrize("call, message", [
    (lambda: sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=1), "sobol_indices: n_samples must be"),
    (lambda: sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=8, ci_level=1.5), "ci_level must be in"),
    (lambda: sobol_indices(None, None, ISHIGAMI, ishigami, n_samples=8, n_bootstrap=0), "n_bootstrap must be"),
    (lambda: sobol_indices(None, None, ISHIGAMI, lambda s: s["x1"][:3], n_samples=8),
     r"qoi_fn must return one value per sample, shape \(40,\)"),
    (lambda: sobol_indices(None, None, ISHIGAMI, lambda s: np.where(s["x1"] > 0, np.nan, 1.0), n_samples=8),
     "qoi_fn gave non-finite values for .* samples"),
    (lambda: sobol_indices(None, None, ISHIGAMI, "f", n_samples=8), "qoi_fn must be callable"),
    (lambda: saltelli_sample(ISHIGAMI, 8, 0, sampling="lhs"), "sampling must be 'iid' or 'sobol'"),
    (lambda: morris_screening(None, None, ISHIGAMI, ishigami, levels=5), "levels must be an even integer >= 4"),
    (lambda: morris_screening(None, None, ISHIGAMI, ishigami, n_trajectories=1), "n_trajectories must be"),
    (lambda: morris_sample({"n": Poisson(1.0)}, 4, 4, 0), r"distributions\['n'\] \(Poisson\) must be a scalar"),
    (lambda: sobol_indices(object(), None, ISHIGAMI, ishigami, n_samples=8), "t_span is needed"),
])
def test_sensitivity_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()
