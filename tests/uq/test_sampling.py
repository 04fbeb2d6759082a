"""Samplers: LHS stratification, QMC discrepancy beside scipy's own generators, reproducibility, errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
import scipy.stats.qmc as qmc

from jaxonomy.uq import (CorrelatedMarginals, Exponential, MultivariateNormal, Normal, Poisson, Uniform,
                         halton_sequence, latin_hypercube_centered_sample, latin_hypercube_sample,
                         quasi_monte_carlo, sample_parameters, sobol_sequence)

DISTS = {"a.k": Uniform(0.0, 1.0), "b.c": Normal(0.0, 1.0), "c.r": Exponential(2.0)}


def _to_unit(s):
    return np.stack([s["a.k"], scipy.stats.norm.cdf(s["b.c"]), scipy.stats.expon(scale=0.5).cdf(s["c.r"])], axis=1)


def test_lhs_one_point_per_stratum():
    n = 100
    for sampler in (latin_hypercube_sample, latin_hypercube_centered_sample):
        u = _to_unit(sampler(DISTS, n, 7))
        strata = np.floor(u * n).astype(int)
        for j in range(3):
            assert sorted(strata[:, j]) == list(range(n))
    centred = _to_unit(latin_hypercube_centered_sample(DISTS, n))
    np.testing.assert_allclose(np.sort(centred[:, 0]), (np.arange(n) + 0.5) / n, atol=1e-12)
    np.testing.assert_array_equal(latin_hypercube_centered_sample(DISTS, n)["b.c"],
                                  latin_hypercube_centered_sample(DISTS, n, None)["b.c"])


def test_lhs_variance_reduction_on_a_linear_function():
    # For an additive function LHS removes the main-effect variance: its mean estimate beats IID by far.
    est_lhs, est_iid = [], []
    for seed in range(12):
        s = latin_hypercube_sample(DISTS, 64, seed)
        t = sample_parameters(DISTS, 64, seed)
        est_lhs.append(np.mean(s["a.k"] + s["b.c"] + s["c.r"]))
        est_iid.append(np.mean(t["a.k"] + t["b.c"] + t["c.r"]))
    assert np.std(est_lhs) < 0.2 * np.std(est_iid)


def test_sobol_and_halton_discrepancy_beside_scipy():
    n, d = 256, 4
    ours_sobol = sobol_sequence(n, d, seed=3)
    ref_sobol = qmc.Sobol(d, scramble=True, seed=3).random(n)
    np.testing.assert_array_equal(ours_sobol, ref_sobol)
    iid = np.random.default_rng(0).random((n, d))
    d_iid = qmc.discrepancy(iid)
    d_halton = qmc.discrepancy(halton_sequence(n, d))
    d_halton_s = qmc.discrepancy(halton_sequence(n, d, scramble=True, seed=1))
    d_scipy_halton = qmc.discrepancy(qmc.Halton(d, scramble=True, seed=1).random(n))
    assert qmc.discrepancy(ours_sobol) < 0.2 * d_iid
    assert d_halton < 0.3 * d_iid and d_halton_s < 0.3 * d_iid
    # Within a factor 2 of scipy's scrambled Halton.
    assert d_halton_s < 2 * d_scipy_halton
    # Unscrambled Halton is scipy's sequence without its first point (index 0, the origin).
    np.testing.assert_allclose(halton_sequence(n, d), qmc.Halton(d, scramble=False).random(n + 1)[1:], atol=1e-15)


def test_quasi_monte_carlo_through_ppf():
    s = quasi_monte_carlo(DISTS, 1024, seed=0)
    u = _to_unit(s)
    np.testing.assert_allclose(u, sobol_sequence(1024, 3, seed=0), atol=1e-12)
    assert abs(s["b.c"].mean()) < 0.01 and abs(s["c.r"].mean() - 0.5) < 0.01
    h = quasi_monte_carlo(DISTS, 100, sequence="halton", scramble=False)
    np.testing.assert_allclose(_to_unit(h), halton_sequence(100, 3), atol=1e-12)
    unscrambled = quasi_monte_carlo(DISTS, 64, scramble=False)
    assert np.all(np.isfinite(unscrambled["b.c"]))


def test_joint_distributions_in_samplers():
    cov = [[1.0, 0.5], [0.5, 1.0]]
    dists = {"p.v": MultivariateNormal([0.0, 1.0], cov), "p.w": CorrelatedMarginals([Uniform(0, 1), Normal(0, 1)],
                                                                                      [[1, 0.3], [0.3, 1]]),
             "p.k": Uniform(1.0, 2.0)}
    for s in (sample_parameters(dists, 4096, 0), latin_hypercube_sample(dists, 4096, 0),
              quasi_monte_carlo(dists, 4096, seed=0)):
        assert s["p.v"].shape == (4096, 2) and s["p.w"].shape == (4096, 2) and s["p.k"].shape == (4096,)
        np.testing.assert_allclose(np.cov(s["p.v"].T), cov, atol=0.06)


def test_reproducible_from_key():
    a = sample_parameters(DISTS, 10, 5)
    b = sample_parameters(DISTS, 10, 5)
    c = sample_parameters(DISTS, 10, 6)
    for k in DISTS:
        np.testing.assert_array_equal(a[k], b[k])
        assert not np.array_equal(a[k], c[k])
    np.testing.assert_array_equal(latin_hypercube_sample(DISTS, 10, 1)["b.c"],
                                  latin_hypercube_sample(DISTS, 10, 1)["b.c"])
    np.testing.assert_array_equal(halton_sequence(10, 2, scramble=True, seed=4),
                                  halton_sequence(10, 2, scramble=True, seed=4))


@pytest.mark.parametrize("call, message", [
    (lambda: sample_parameters({}, 10, 0), "sample_parameters: distributions must be a non-empty dict"),
    (lambda: sample_parameters({"k": 1.0}, 10, 0), r"distributions\['k'\] must be a jaxonomy.uq distribution"),
    (lambda: sample_parameters(DISTS, 0, 0), "sample_parameters: n must be an integer >= 1"),
    (lambda: latin_hypercube_sample({"n": Poisson(2.0)}, 10, 0), r"distributions\['n'\] \(Poisson\) is discrete"),
    (lambda: quasi_monte_carlo(DISTS, 8, sequence="niederreiter"), "sequence must be 'sobol' or 'halton'"),
    (lambda: halton_sequence(8, 2, base_primes=[2, 2]), "base_primes must be distinct integers >= 2"),
    (lambda: halton_sequence(8, 2, base_primes=[1, 3]), "base_primes must be distinct integers >= 2"),
    (lambda: halton_sequence(8, 3, base_primes=[2, 3]), "base_primes needs d=3 bases"),
    (lambda: sobol_sequence(8, 0), "sobol_sequence: d must be an integer >= 1"),
    (lambda: sobol_sequence(8, 2, seed="x"), "sobol_sequence: seed must be an int"),
])
def test_sampler_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()
