"""Propagation over time, Sobol through simulate_batch and local sensitivities on the damped oscillator,
against its closed form (and quadrature of it for the exact mean and variance)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from jaxonomy.framework.errors import SimulationError
from jaxonomy.uq import Normal, Uniform, local_sensitivities, propagate_uncertainty, sobol_indices

from .oscillator import TIGHT, make_oscillator, x_closed_form

T = 5.0
DISTS = {"osc.k": Uniform(3.0, 5.0), "osc.c": Uniform(0.2, 0.6)}


def _exact_moments():
    """E and Var of x(T) over the uniform (k, c) by 60 x 60 Gauss-Legendre quadrature of the closed form."""
    z, w = leggauss(60)
    k = 4.0 + 1.0 * z
    c = 0.4 + 0.2 * z
    kk, cc = np.meshgrid(k, c, indexing="ij")
    ww = np.outer(w, w) / 4.0
    x = x_closed_form(T, kk, cc)
    mean = float(np.sum(ww * x))
    return mean, float(np.sum(ww * x ** 2) - mean ** 2)


def test_propagation_mean_variance_against_closed_form():
    diagram, rec = make_oscillator()
    grid = np.linspace(0.0, T, 51)
    res = propagate_uncertainty(diagram, (0.0, T), DISTS, 1000, rec, key=3, options=TIGHT, time_grid=grid,
                                chunk_size=256)
    assert res.n_chunks == 4 and res.n_failed == 0 and res.exact_percentiles
    x = res.mean["x"][:, 0]
    # The statistics are those of the closed form on the very samples that ran: to the solver tolerance at
    # t_end, to simulate_batch's linear resampling of the solver steps onto the grid in between.
    ref = x_closed_form(grid[:, None], res.samples["osc.k"][None, :], res.samples["osc.c"][None, :])
    for got, want in ((x, ref.mean(axis=1)), (res.std["x"][:, 0], ref.std(axis=1)),
                      (res.percentiles["x"][:, :, 0], np.percentile(ref, [5, 50, 95], axis=1))):
        np.testing.assert_allclose(got[..., -1], want[..., -1], atol=1e-7)
        np.testing.assert_allclose(got, want, atol=5e-4)
    # ... and the Monte Carlo (LHS) estimates of E, Var of x(T) match the exact moments.
    mean, var = _exact_moments()
    sd = np.sqrt(var)
    assert abs(x[-1] - mean) < 4 * sd / np.sqrt(1000)
    assert abs(res.std["x"][-1, 0] ** 2 / var - 1) < 0.1


def test_failures_are_reported_by_sample_index():
    diagram, rec = make_oscillator()
    samples = {"osc.k": np.full(6, 4.0), "osc.c": np.array([0.4, 0.3, -500.0, 0.5, 0.2, 0.4])}
    res = propagate_uncertainty(diagram, (0.0, T), samples=samples, recorded_signals=rec, chunk_size=4,
                                time_grid=np.linspace(0, T, 11), options=TIGHT.replace(max_steps=3000))
    assert res.n_failed == 1 and list(res.failures) == [2] and res.n_succeeded == 5
    good = np.array([0, 1, 3, 4, 5])
    np.testing.assert_allclose(res.mean["x"][-1, 0], x_closed_form(T, 4.0, samples["osc.c"][good]).mean(),
                               atol=1e-7)
    with pytest.raises(SimulationError, match="1 of 6 runs failed .*sample 2:"):
        propagate_uncertainty(diagram, (0.0, T), samples=samples, recorded_signals=rec, chunk_size=4,
                              time_grid=np.linspace(0, T, 11), options=TIGHT.replace(max_steps=3000),
                              raise_on_failure=True)


def test_reservoir_keeps_at_most_max_kept():
    diagram, rec = make_oscillator()
    res = propagate_uncertainty(diagram, (0.0, T), DISTS, 300, rec, key=0, time_grid=np.linspace(0, T, 11),
                                chunk_size=128, max_kept=100, percentiles=(50.0,))
    assert not res.exact_percentiles
    ref = x_closed_form(T, res.samples["osc.k"], res.samples["osc.c"])
    # Median of a random 100 of 300: within the spread, not equal.
    assert abs(res.percentiles["x"][0, -1, 0] - np.median(ref)) < 0.5 * ref.std()


def test_sobol_through_simulate_batch_matches_the_closed_form():
    diagram, rec = make_oscillator()
    common = dict(n_samples=128, key=5, n_bootstrap=20)
    sim = sobol_indices(diagram, (0.0, T), DISTS, lambda r: r.outputs["x"][:, -1, 0], recorded_signals=rec,
                        options=TIGHT, **common)
    ref = sobol_indices(None, None, DISTS, lambda s: x_closed_form(T, s["osc.k"], s["osc.c"]), **common)
    for name in DISTS:
        for key in ("first_order", "total_order"):
            assert abs(sim[name][key] - ref[name][key]) < 1e-6


def test_local_sensitivities_against_finite_differences():
    diagram, _ = make_oscillator()
    dists = {"osc.k": Normal(4.0, 0.2), "osc.c": Normal(0.4, 0.05)}
    res = local_sensitivities(diagram, (0.0, T), {}, lambda r: r.context[diagram["osc"].system_id]
                              .continuous_state[0], distributions=dists, options=TIGHT)
    h = 1e-5
    dk = (x_closed_form(T, 4.0 + h, 0.4) - x_closed_form(T, 4.0 - h, 0.4)) / (2 * h)
    dc = (x_closed_form(T, 4.0, 0.4 + h) - x_closed_form(T, 4.0, 0.4 - h)) / (2 * h)
    assert abs(float(res.value) - x_closed_form(T, 4.0, 0.4)) < 1e-8
    assert abs(float(res.gradient["osc.k"]) - dk) < 1e-6 and abs(float(res.gradient["osc.c"]) - dc) < 1e-6
    assert abs(float(res.scaled["osc.k"]) - 0.2 * dk) < 1e-6
    share = (0.2 * dk) ** 2 / ((0.2 * dk) ** 2 + (0.05 * dc) ** 2)
    assert abs(res.variance_share["osc.k"] - share) < 1e-6


@pytest.mark.parametrize("kwargs, message", [
    (dict(recorded_signals=None), "recorded_signals=.* is needed"),
    (dict(chunk_size=0), "chunk_size must be an integer >= 1"),
    (dict(percentiles=(5, 150)), r"percentiles must be in \[0, 100\]"),
    (dict(sampler="grid"), "sampler must be 'iid', 'lhs', 'sobol' or 'halton'"),
    (dict(samples={"osc.k": np.ones(3)}), "give distributions or samples, not both"),
])
def test_propagation_errors(kwargs, message):
    diagram, rec = make_oscillator()
    args = dict(distributions=DISTS, n_samples=4, recorded_signals=rec)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        propagate_uncertainty(diagram, (0.0, T), **args)
