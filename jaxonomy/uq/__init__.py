"""Uncertainty quantification: distributions, samplers, Sobol and Morris sensitivity,
aleatoric/epistemic splits, risk measures and propagation over time (docs/uq.md)."""

from __future__ import annotations

from .distributions import (Bernoulli, Beta, Categorical, CorrelatedMarginals, Distribution, DistributionKind,
                            Exponential, Gamma, LogNormal, MultivariateNormal, Normal, Pareto, Poisson, Triangular,
                            Uniform, Weibull)
from .quasi_mc import halton_sequence, quasi_monte_carlo, sobol_sequence
from .morris import morris_sample, morris_screening
from .sampling import latin_hypercube_centered_sample, latin_hypercube_sample, sample_parameters
from .sobol import saltelli_sample, sobol_indices

__all__ = [
    "Distribution", "DistributionKind", "Uniform", "Normal", "LogNormal", "Triangular", "Exponential", "Beta",
    "Gamma", "Weibull", "Pareto", "Poisson", "Bernoulli", "Categorical", "MultivariateNormal",
    "CorrelatedMarginals",
    "sample_parameters", "latin_hypercube_sample", "latin_hypercube_centered_sample",
    "quasi_monte_carlo", "sobol_sequence", "halton_sequence",
    "saltelli_sample", "sobol_indices", "morris_sample", "morris_screening",
]
