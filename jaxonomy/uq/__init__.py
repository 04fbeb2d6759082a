"""Uncertainty quantification: distributions, samplers, Sobol and Morris sensitivity,
aleatoric/epistemic splits, risk measures and propagation over time (docs/uq.md)."""

from __future__ import annotations

from .aleatoric_epistemic import (conditional_monte_carlo, conditional_value_at_risk, decompose_variance,
                                  decompose_variance_sobol, importance_sample, mean_and_variance_by_kind,
                                  monte_carlo_with_kinds, quantile_summary, split_distributions_by_kind,
                                  value_at_risk, vmap_qoi)
from .batching import chunked_runner
from .distributions import (Bernoulli, Beta, Categorical, CorrelatedMarginals, Distribution, DistributionKind,
                            Exponential, Gamma, LogNormal, MultivariateNormal, Normal, Pareto, Poisson, Triangular,
                            Uniform, Weibull)
from .quasi_mc import halton_sequence, quasi_monte_carlo, sobol_sequence
from .local import LocalSensitivities, local_sensitivities
from .morris import morris_sample, morris_screening
from .plots import plot_indices, plot_percentile_bands
from .propagation import PropagationResult, propagate_uncertainty
from .sampling import latin_hypercube_centered_sample, latin_hypercube_sample, sample_parameters
from .sobol import saltelli_sample, sobol_indices

__all__ = [
    "Distribution", "DistributionKind", "Uniform", "Normal", "LogNormal", "Triangular", "Exponential", "Beta",
    "Gamma", "Weibull", "Pareto", "Poisson", "Bernoulli", "Categorical", "MultivariateNormal",
    "CorrelatedMarginals",
    "sample_parameters", "latin_hypercube_sample", "latin_hypercube_centered_sample",
    "quasi_monte_carlo", "sobol_sequence", "halton_sequence",
    "saltelli_sample", "sobol_indices", "morris_sample", "morris_screening",
    "split_distributions_by_kind", "monte_carlo_with_kinds", "mean_and_variance_by_kind", "decompose_variance",
    "decompose_variance_sobol", "conditional_monte_carlo", "importance_sample", "quantile_summary",
    "value_at_risk", "conditional_value_at_risk", "vmap_qoi",
    "propagate_uncertainty", "PropagationResult", "local_sensitivities", "LocalSensitivities",
    "plot_percentile_bands", "plot_indices", "chunked_runner",
]
