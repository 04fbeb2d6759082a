"""Distributions against scipy.stats: moments of large samples, ppf, cdf, log densities; errors."""

from __future__ import annotations

import jax
import numpy as np
import pytest
import scipy.stats

from jaxonomy.uq import (Bernoulli, Beta, Categorical, CorrelatedMarginals, Exponential, Gamma, LogNormal,
                         MultivariateNormal, Normal, Pareto, Poisson, Triangular, Uniform, Weibull)

CONTINUOUS = [Uniform(-1.0, 3.0), Normal(1.0, 0.5), LogNormal(0.2, 0.3), Triangular(0.0, 0.3, 2.0),
              Exponential(2.0), Beta(2.0, 5.0), Gamma(3.0, 0.5), Weibull(1.5, 2.0), Pareto(1.0, 4.5)]
N = 50_000


# JAX's rejection samplers (gamma, beta, poisson) take 5-15 s to compile here: their moment tests are slow.
SLOW = pytest.mark.slow
MOMENTS = [pytest.param(d, marks=SLOW) if type(d).__name__ in ("Beta", "Gamma") else d for d in CONTINUOUS]


@pytest.mark.parametrize("dist", MOMENTS, ids=lambda d: type(d).__name__)
def test_continuous_sampling_against_scipy(dist):
    ref = dist.to_scipy()
    x = np.asarray(dist.sample(jax.random.PRNGKey(1), (N,)))
    mean, var = ref.stats(moments="mv")
    # Sample mean within 5 standard errors, sample variance within 8 % (Pareto's 4th moment is finite at alpha 4.5).
    assert abs(x.mean() - mean) < 5 * np.sqrt(var / N)
    assert abs(x.var() / var - 1) < 0.08
    # Kolmogorov-Smirnov against scipy's cdf: the sampler draws the right law, not just the moments.
    assert scipy.stats.kstest(x[:20000], ref.cdf).pvalue > 1e-4


@pytest.mark.parametrize("dist", CONTINUOUS, ids=lambda d: type(d).__name__)
def test_continuous_functions_against_scipy(dist):
    ref = dist.to_scipy()
    u = np.array([0.01, 0.2, 0.5, 0.8, 0.99])
    np.testing.assert_allclose(np.asarray(dist.ppf(u)), ref.ppf(u), rtol=1e-10)
    pts = ref.ppf(u)
    np.testing.assert_allclose(np.asarray(dist.cdf(pts)), u, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(dist.log_pdf(pts)), ref.logpdf(pts), rtol=1e-9)


def test_same_key_same_draws():
    d = LogNormal(2.0, 1.0)
    a = d.sample(jax.random.PRNGKey(3), (5,))
    np.testing.assert_array_equal(a, d.sample(jax.random.PRNGKey(3), (5,)))
    np.testing.assert_array_equal(a, d.sample(3, (5,)))


@pytest.mark.parametrize("dist", [pytest.param(Poisson(3.5), marks=SLOW), Bernoulli(0.3), Categorical([1.0, 2.0, 5.0], [0.2, 0.5, 0.3])],
                         ids=lambda d: type(d).__name__)
def test_discrete_against_scipy(dist):
    ref = dist.to_scipy()
    x = np.asarray(dist.sample(jax.random.PRNGKey(2), (N,)))
    mean, var = ref.stats(moments="mv")
    assert abs(x.mean() - mean) < 5 * np.sqrt(var / N)
    assert abs(x.var() / var - 1) < 0.08
    support = np.unique(x)
    np.testing.assert_allclose(np.asarray(dist.log_pmf(support)), ref.logpmf(support), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(dist.cdf(support)), ref.cdf(support), rtol=1e-10)
    assert not hasattr(dist, "ppf")


def test_gumbel_softmax_relaxation():
    cat = Categorical([1.0, 2.0, 5.0], [0.2, 0.5, 0.3])
    cold = np.asarray(cat.differentiable_sample(jax.random.PRNGKey(0), (N,), temperature=1e-3))
    # At low temperature a relaxed draw is (almost always) one of the values, with the categorical frequencies.
    near = np.isclose(cold[:, None], np.array(cat.values)[None, :], atol=1e-2)
    assert near.any(axis=1).mean() > 0.98
    np.testing.assert_allclose(near.mean(axis=0), cat.probs, atol=0.015)
    draws = np.asarray(Bernoulli(0.3).differentiable_sample(jax.random.PRNGKey(4), (N,), temperature=1e-3))
    assert abs(draws.mean() - 0.3) < 0.01 and draws.min() >= 0 and draws.max() <= 1


def test_relaxation_gradient_against_finite_differences():
    def mean_draw(p):
        return Bernoulli(p).differentiable_sample(jax.random.PRNGKey(5), (4000,), temperature=0.5).mean()

    g = float(jax.grad(mean_draw)(0.3))
    h = 1e-6
    fd = (float(mean_draw(0.3 + h)) - float(mean_draw(0.3 - h))) / (2 * h)
    assert g > 0 and abs(g - fd) < 1e-6 * max(1.0, abs(fd))


def test_multivariate_normal():
    cov = np.array([[1.0, 0.6], [0.6, 2.0]])
    mvn = MultivariateNormal([1.0, -1.0], cov)
    x = np.asarray(mvn.sample(jax.random.PRNGKey(0), (N,)))
    assert x.shape == (N, 2)
    np.testing.assert_allclose(x.mean(axis=0), [1.0, -1.0], atol=0.015)
    np.testing.assert_allclose(np.cov(x.T), cov, atol=0.03)
    pts = np.array([[0.5, 0.0], [1.0, -1.0]])
    np.testing.assert_allclose(np.asarray(mvn.log_pdf(pts)), mvn.to_scipy().logpdf(pts), rtol=1e-10)
    assert abs(mvn.cdf(np.array([1.0, -1.0])) - mvn.to_scipy().cdf(np.array([1.0, -1.0]))) < 1e-3
    with pytest.raises(NotImplementedError, match="no ppf"):
        mvn.ppf(0.5)


def test_correlated_marginals_copula():
    corr = np.array([[1.0, 0.7], [0.7, 1.0]])
    cm = CorrelatedMarginals([Exponential(1.0), Uniform(0.0, 2.0)], corr)
    x = np.asarray(cm.sample(jax.random.PRNGKey(0), (N,)))
    # Marginals keep their law; the normal scores carry the copula's correlation.
    assert scipy.stats.kstest(x[:20000, 0], scipy.stats.expon().cdf).pvalue > 1e-4
    assert scipy.stats.kstest(x[:20000, 1], scipy.stats.uniform(0, 2).cdf).pvalue > 1e-4
    z = scipy.special.ndtri(np.stack([1 - np.exp(-x[:, 0]), x[:, 1] / 2], axis=1))
    assert abs(np.corrcoef(z.T)[0, 1] - 0.7) < 0.01
    # Density integrates against the scipy bivariate normal through the change of variables.
    pt = np.array([[0.5, 1.2]])
    u = np.array([1 - np.exp(-0.5), 0.6])
    zz = scipy.special.ndtri(u)
    ref = (scipy.stats.multivariate_normal(np.zeros(2), corr).logpdf(zz) - scipy.stats.norm.logpdf(zz).sum()
           + scipy.stats.expon().logpdf(0.5) + scipy.stats.uniform(0, 2).logpdf(1.2))
    np.testing.assert_allclose(np.asarray(cm.log_pdf(pt))[0], ref, rtol=1e-9)
    with pytest.raises(NotImplementedError, match="no ppf"):
        cm.ppf(0.5)


@pytest.mark.parametrize("make, message", [
    (lambda: Uniform(2.0, 1.0), "Uniform: high must be > low"),
    (lambda: Normal(0.0, -1.0), "Normal: scale must be a finite number > 0"),
    (lambda: LogNormal(0.0, 0.0), "LogNormal: sigma"),
    (lambda: Triangular(0.0, 3.0, 2.0), "Triangular: need low <= mode <= high"),
    (lambda: Exponential(0.0), "Exponential: rate"),
    (lambda: Beta(-1.0, 1.0), "Beta: alpha"),
    (lambda: Gamma(1.0, float("nan")), "Gamma: scale"),
    (lambda: Weibull(0.0, 1.0), "Weibull: shape_param"),
    (lambda: Pareto(1.0, -2.0), "Pareto: alpha"),
    (lambda: Poisson(-1.0), "Poisson: rate"),
    (lambda: Bernoulli(1.5), r"Bernoulli: p must be in \[0, 1\]"),
    (lambda: Categorical([1.0, 2.0], [0.5, 0.6]), "Categorical: probs must be >= 0 and sum to 1"),
    (lambda: Categorical([1.0, 2.0], [1.0]), "Categorical: probs must have one entry per value"),
    (lambda: MultivariateNormal([0.0, 0.0], [[1.0, 2.0], [2.0, 1.0]]), "MultivariateNormal: cov must be positive"),
    (lambda: MultivariateNormal([0.0], [[1.0, 0.0], [0.0, 1.0]]), "MultivariateNormal: cov must be 1x1"),
    (lambda: CorrelatedMarginals([Poisson(1.0)], [[1.0]]), r"CorrelatedMarginals: marginals\[0\] \(Poisson\)"),
    (lambda: CorrelatedMarginals([Normal(0, 1), Normal(0, 1)], [[2.0, 0.0], [0.0, 1.0]]), "ones on its diagonal"),
    (lambda: Normal(0.0, 1.0, kind="vague"), "Normal: kind must be 'aleatoric' or 'epistemic'"),
    (lambda: Normal(0.0, 1.0).sample("seed", (2,)), "key must be a jax.random.PRNGKey"),
    (lambda: Bernoulli(0.5).differentiable_sample(0, (2,), temperature=0.0), "temperature must be > 0"),
])
def test_errors_name_the_argument(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_kind_is_keyword_only():
    assert Normal(0.0, 1.0, kind="epistemic").kind == "epistemic"
    with pytest.raises(TypeError):
        Normal(0.0, 1.0, "epistemic")
