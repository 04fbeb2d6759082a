"""Probability distributions for uncertain parameters.

Frozen dataclasses with positional arguments plus the keyword-only
`kind="aleatoric"|"epistemic"`. Continuous ones have `sample(key, shape)`,
`ppf(u)`, `log_pdf(x)` and `cdf(x)`; discrete ones `log_pmf` instead of
`log_pdf` and no `ppf`; the joint ones draw `(*shape, n_dim)` arrays.

`sample`, `log_pdf`, `cdf` and the closed-form `ppf`s are JAX functions (they
trace, vmap and differentiate). `Beta.ppf` and `Gamma.ppf` have no closed form
and run on the host through SciPy. `to_scipy()` gives the equivalent frozen
`scipy.stats` distribution (the tests check moments and functions against it).

```python
import jax
from jaxonomy.uq import Normal
x = Normal(1.0, 0.5).sample(jax.random.PRNGKey(0), (1000,))
```
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, Sequence

import jax
import jax.numpy as jnp
import jax.scipy.special as jsp
import jax.scipy.stats as jst
import numpy as np
import scipy.special
import scipy.stats

__all__ = [
    "DistributionKind", "Distribution", "Uniform", "Normal", "LogNormal", "Triangular", "Exponential", "Beta",
    "Gamma", "Weibull", "Pareto", "Poisson", "Bernoulli", "Categorical", "MultivariateNormal",
    "CorrelatedMarginals", "as_key", "host_rng",
]

DistributionKind = Literal["aleatoric", "epistemic"]


def as_key(key: Any, who: str = "key") -> jax.Array:
    """A JAX PRNG key from a key, an int seed, or None (PRNGKey(0))."""
    if key is None:
        return jax.random.PRNGKey(0)
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.PRNGKey(int(key))
    try:
        arr = jnp.asarray(key)
    except TypeError:
        arr = None
    if arr is not None and (jnp.issubdtype(arr.dtype, jax.dtypes.prng_key)
                            or (arr.shape == (2,) and arr.dtype == jnp.uint32)):
        return arr
    raise ValueError(f"{who} must be a jax.random.PRNGKey, an int seed or None, got {type(key).__name__}")


def _traced(value: Any) -> bool:
    """Parameters traced by jit/grad are not checked (their values are not known)."""
    return isinstance(value, jax.core.Tracer)


def host_rng(key: Any, who: str = "key") -> np.random.Generator:
    """A NumPy generator seeded by the bits of a JAX key (or int seed): host-side sampling (permutations,
    grids) stays reproducible from the same key without dispatching JAX ops one by one."""
    k = as_key(key, who)
    bits = np.asarray(jax.random.key_data(k) if jnp.issubdtype(k.dtype, jax.dtypes.prng_key) else k)
    return np.random.default_rng([int(b) for b in bits.ravel()])


def _positive(owner: str, name: str, value: Any) -> float:
    if _traced(value):
        return value
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{owner}: {name} must be a finite number > 0, got {value!r}")
    return v


def _finite(owner: str, name: str, value: Any) -> float:
    if _traced(value):
        return value
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")
    return v


def _shape(shape: Any) -> tuple:
    if isinstance(shape, (int, np.integer)):
        return (int(shape),)
    return tuple(int(s) for s in shape)


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Base of all distributions: `kind` says whether the uncertainty is aleatoric or epistemic."""

    def __post_init__(self):
        if self.kind not in ("aleatoric", "epistemic"):
            raise ValueError(f"{type(self).__name__}: kind must be 'aleatoric' or 'epistemic', got {self.kind!r}")
        self._check()

    def _check(self) -> None:
        pass

    #: number of columns of the unit cube this distribution takes (joint ones: n_dim)
    @property
    def n_dim(self) -> int:
        return 1

    #: True for a scalar distribution sampled through its ppf
    has_ppf = True
    #: True for a joint distribution drawing (*shape, n_dim) arrays
    joint = False

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points of the unit cube (shape (n,) or (n, n_dim)) to samples."""
        return np.asarray(self.ppf(u))


@dataclasses.dataclass(frozen=True)
class Uniform(Distribution):
    low: float
    high: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        lo, hi = _finite("Uniform", "low", self.low), _finite("Uniform", "high", self.high)
        if not hi > lo:
            raise ValueError(f"Uniform: high must be > low, got low={self.low!r}, high={self.high!r}")

    def sample(self, key, shape=()):
        return jax.random.uniform(as_key(key), _shape(shape), minval=self.low, maxval=self.high)

    def ppf(self, u):
        return self.low + (self.high - self.low) * jnp.asarray(u)

    def log_pdf(self, x):
        x = jnp.asarray(x)
        inside = (x >= self.low) & (x <= self.high)
        return jnp.where(inside, -jnp.log(self.high - self.low), -jnp.inf)

    def cdf(self, x):
        return jnp.clip((jnp.asarray(x) - self.low) / (self.high - self.low), 0.0, 1.0)

    def to_scipy(self):
        return scipy.stats.uniform(loc=self.low, scale=self.high - self.low)


@dataclasses.dataclass(frozen=True)
class Normal(Distribution):
    loc: float
    scale: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _finite("Normal", "loc", self.loc)
        _positive("Normal", "scale", self.scale)

    def sample(self, key, shape=()):
        return self.loc + self.scale * jax.random.normal(as_key(key), _shape(shape))

    def ppf(self, u):
        return self.loc + self.scale * jsp.ndtri(jnp.asarray(u))

    def log_pdf(self, x):
        return jst.norm.logpdf(jnp.asarray(x), self.loc, self.scale)

    def cdf(self, x):
        return jst.norm.cdf(jnp.asarray(x), self.loc, self.scale)

    def to_scipy(self):
        return scipy.stats.norm(self.loc, self.scale)


@dataclasses.dataclass(frozen=True)
class LogNormal(Distribution):
    """exp(N(mu, sigma^2)): `mu`, `sigma` are the mean and standard deviation of log x."""

    mu: float
    sigma: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _finite("LogNormal", "mu", self.mu)
        _positive("LogNormal", "sigma", self.sigma)

    def sample(self, key, shape=()):
        return jnp.exp(self.mu + self.sigma * jax.random.normal(as_key(key), _shape(shape)))

    def ppf(self, u):
        return jnp.exp(self.mu + self.sigma * jsp.ndtri(jnp.asarray(u)))

    def log_pdf(self, x):
        x = jnp.asarray(x)
        safe = jnp.where(x > 0, x, 1.0)
        lp = jst.norm.logpdf(jnp.log(safe), self.mu, self.sigma) - jnp.log(safe)
        return jnp.where(x > 0, lp, -jnp.inf)

    def cdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x > 0, jst.norm.cdf(jnp.log(jnp.where(x > 0, x, 1.0)), self.mu, self.sigma), 0.0)

    def to_scipy(self):
        return scipy.stats.lognorm(s=self.sigma, scale=math.exp(self.mu))


@dataclasses.dataclass(frozen=True)
class Triangular(Distribution):
    low: float
    mode: float
    high: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        lo, m, hi = (_finite("Triangular", n, getattr(self, n)) for n in ("low", "mode", "high"))
        if not (lo <= m <= hi and hi > lo):
            raise ValueError(f"Triangular: need low <= mode <= high and low < high, got low={self.low!r}, "
                             f"mode={self.mode!r}, high={self.high!r}")

    @property
    def _c(self):
        return (self.mode - self.low) / (self.high - self.low)

    def sample(self, key, shape=()):
        return self.ppf(jax.random.uniform(as_key(key), _shape(shape)))

    def ppf(self, u):
        u = jnp.asarray(u)
        a, b, c = self.low, self.high, self.mode
        left = a + jnp.sqrt(u * (b - a) * (c - a))
        right = b - jnp.sqrt((1 - u) * (b - a) * (b - c))
        return jnp.where(u < self._c, left, right)

    def log_pdf(self, x):
        x = jnp.asarray(x)
        a, b, c = self.low, self.high, self.mode
        up = 2 * (x - a) / ((b - a) * max(c - a, 1e-300))
        down = 2 * (b - x) / ((b - a) * max(b - c, 1e-300))
        pdf = jnp.where(x < c, up, jnp.where(x == c, 2 / (b - a), down))
        pdf = jnp.where((x >= a) & (x <= b), pdf, 0.0)
        return jnp.log(pdf)

    def cdf(self, x):
        x = jnp.asarray(x)
        a, b, c = self.low, self.high, self.mode
        left = (x - a) ** 2 / ((b - a) * max(c - a, 1e-300))
        right = 1 - (b - x) ** 2 / ((b - a) * max(b - c, 1e-300))
        return jnp.where(x <= a, 0.0, jnp.where(x >= b, 1.0, jnp.where(x <= c, left, right)))

    def to_scipy(self):
        return scipy.stats.triang(c=self._c, loc=self.low, scale=self.high - self.low)


@dataclasses.dataclass(frozen=True)
class Exponential(Distribution):
    rate: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _positive("Exponential", "rate", self.rate)

    def sample(self, key, shape=()):
        return jax.random.exponential(as_key(key), _shape(shape)) / self.rate

    def ppf(self, u):
        return -jnp.log1p(-jnp.asarray(u)) / self.rate

    def log_pdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x >= 0, jnp.log(self.rate) - self.rate * x, -jnp.inf)

    def cdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x >= 0, -jnp.expm1(-self.rate * x), 0.0)

    def to_scipy(self):
        return scipy.stats.expon(scale=1.0 / self.rate)


@dataclasses.dataclass(frozen=True)
class Beta(Distribution):
    """Beta(alpha, beta) on [0, 1]. `ppf` runs on the host (`scipy.special.betaincinv`)."""

    alpha: float
    beta: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _positive("Beta", "alpha", self.alpha)
        _positive("Beta", "beta", self.beta)

    def sample(self, key, shape=()):
        return jax.random.beta(as_key(key), self.alpha, self.beta, _shape(shape))

    def ppf(self, u):
        return scipy.special.betaincinv(self.alpha, self.beta, np.asarray(u, dtype=float))

    def log_pdf(self, x):
        return jst.beta.logpdf(jnp.asarray(x), self.alpha, self.beta)

    def cdf(self, x):
        return jst.beta.cdf(jnp.asarray(x), self.alpha, self.beta)

    def to_scipy(self):
        return scipy.stats.beta(self.alpha, self.beta)


@dataclasses.dataclass(frozen=True)
class Gamma(Distribution):
    """Gamma with shape `shape_param` and `scale`. `ppf` runs on the host (`scipy.special.gammaincinv`)."""

    shape_param: float
    scale: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _positive("Gamma", "shape_param", self.shape_param)
        _positive("Gamma", "scale", self.scale)

    def sample(self, key, shape=()):
        return self.scale * jax.random.gamma(as_key(key), self.shape_param, _shape(shape))

    def ppf(self, u):
        return self.scale * scipy.special.gammaincinv(self.shape_param, np.asarray(u, dtype=float))

    def log_pdf(self, x):
        return jst.gamma.logpdf(jnp.asarray(x), self.shape_param, scale=self.scale)

    def cdf(self, x):
        return jst.gamma.cdf(jnp.asarray(x), self.shape_param, scale=self.scale)

    def to_scipy(self):
        return scipy.stats.gamma(self.shape_param, scale=self.scale)


@dataclasses.dataclass(frozen=True)
class Weibull(Distribution):
    shape_param: float
    scale: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _positive("Weibull", "shape_param", self.shape_param)
        _positive("Weibull", "scale", self.scale)

    def sample(self, key, shape=()):
        return self.ppf(jax.random.uniform(as_key(key), _shape(shape)))

    def ppf(self, u):
        return self.scale * (-jnp.log1p(-jnp.asarray(u))) ** (1.0 / self.shape_param)

    def log_pdf(self, x):
        x = jnp.asarray(x)
        k, lam = self.shape_param, self.scale
        z = jnp.where(x > 0, x, 1.0) / lam
        lp = jnp.log(k / lam) + (k - 1) * jnp.log(z) - z ** k
        return jnp.where(x > 0, lp, jnp.where(x == 0, jnp.log(k / lam) if k == 1 else -jnp.inf, -jnp.inf))

    def cdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x > 0, -jnp.expm1(-(jnp.where(x > 0, x, 0.0) / self.scale) ** self.shape_param), 0.0)

    def to_scipy(self):
        return scipy.stats.weibull_min(self.shape_param, scale=self.scale)


@dataclasses.dataclass(frozen=True)
class Pareto(Distribution):
    """Pareto type I: support x >= `scale`, tail index `alpha`."""

    scale: float
    alpha: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)

    def _check(self):
        _positive("Pareto", "scale", self.scale)
        _positive("Pareto", "alpha", self.alpha)

    def sample(self, key, shape=()):
        return self.ppf(jax.random.uniform(as_key(key), _shape(shape)))

    def ppf(self, u):
        return self.scale * (1.0 - jnp.asarray(u)) ** (-1.0 / self.alpha)

    def log_pdf(self, x):
        x = jnp.asarray(x)
        safe = jnp.where(x >= self.scale, x, self.scale)
        lp = jnp.log(self.alpha) + self.alpha * jnp.log(self.scale) - (self.alpha + 1) * jnp.log(safe)
        return jnp.where(x >= self.scale, lp, -jnp.inf)

    def cdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x >= self.scale, 1.0 - (self.scale / jnp.where(x >= self.scale, x, self.scale)) ** self.alpha,
                         0.0)

    def to_scipy(self):
        return scipy.stats.pareto(self.alpha, scale=self.scale)


# ----------------------------------------------------------------------------- discrete


@dataclasses.dataclass(frozen=True)
class Poisson(Distribution):
    rate: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)
    has_ppf = False

    def _check(self):
        _positive("Poisson", "rate", self.rate)

    def sample(self, key, shape=()):
        return jax.random.poisson(as_key(key), self.rate, _shape(shape))

    def log_pmf(self, k):
        return jst.poisson.logpmf(jnp.asarray(k), self.rate)

    def cdf(self, x):
        return jst.poisson.cdf(jnp.asarray(x), self.rate)

    def to_scipy(self):
        return scipy.stats.poisson(self.rate)


def _gumbel_softmax(key, logits, shape, temperature):
    if not float(temperature) > 0:
        raise ValueError(f"differentiable_sample: temperature must be > 0, got {temperature!r}")
    g = jax.random.gumbel(as_key(key), _shape(shape) + logits.shape[-1:])
    return jax.nn.softmax((logits + g) / temperature, axis=-1)


@dataclasses.dataclass(frozen=True)
class Bernoulli(Distribution):
    p: float
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)
    has_ppf = False

    def _check(self):
        p = _finite("Bernoulli", "p", self.p)
        if not _traced(p) and not 0.0 <= p <= 1.0:
            raise ValueError(f"Bernoulli: p must be in [0, 1], got {self.p!r}")

    def sample(self, key, shape=()):
        return jax.random.bernoulli(as_key(key), self.p, _shape(shape)).astype(jnp.float64)

    def log_pmf(self, k):
        k = jnp.asarray(k)
        return jnp.where(k == 1, jnp.log(self.p), jnp.where(k == 0, jnp.log1p(-self.p), -jnp.inf))

    def cdf(self, x):
        x = jnp.asarray(x)
        return jnp.where(x < 0, 0.0, jnp.where(x < 1, 1.0 - self.p, 1.0))

    def differentiable_sample(self, key, shape=(), temperature: float = 1.0):
        """A relaxed draw in (0, 1): the "1" weight of a two-class Gumbel-softmax.

        Differentiable in `p` (through its logits); as `temperature` -> 0 it tends to an exact draw."""
        logits = jnp.log(jnp.stack([1.0 - jnp.asarray(self.p), jnp.asarray(self.p)]))
        return _gumbel_softmax(key, logits, shape, temperature)[..., 1]

    def to_scipy(self):
        return scipy.stats.bernoulli(self.p)


@dataclasses.dataclass(frozen=True)
class Categorical(Distribution):
    """One of `values` with probabilities `probs` (which must sum to 1)."""

    values: Sequence[float]
    probs: Sequence[float]
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)
    has_ppf = False

    def _check(self):
        v, p = np.asarray(self.values, dtype=float), np.asarray(self.probs, dtype=float)
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"Categorical: values must be a non-empty 1-D sequence, got shape {v.shape}")
        if p.shape != v.shape:
            raise ValueError(f"Categorical: probs must have one entry per value ({v.size}), got shape {p.shape}")
        if np.any(p < 0) or abs(p.sum() - 1.0) > 1e-9:
            raise ValueError(f"Categorical: probs must be >= 0 and sum to 1, got sum {p.sum()!r}")
        object.__setattr__(self, "values", tuple(float(x) for x in v))
        object.__setattr__(self, "probs", tuple(float(x) for x in p))

    def sample(self, key, shape=()):
        idx = jax.random.categorical(as_key(key), jnp.log(jnp.asarray(self.probs)), shape=_shape(shape))
        return jnp.asarray(self.values)[idx]

    def log_pmf(self, x):
        x = jnp.asarray(x)[..., None]
        v = jnp.asarray(self.values)
        match = x == v
        lp = jnp.log(jnp.asarray(self.probs))
        return jnp.where(jnp.any(match, axis=-1), jnp.sum(jnp.where(match, lp, 0.0), axis=-1), -jnp.inf)

    def cdf(self, x):
        x = jnp.asarray(x)[..., None]
        return jnp.sum(jnp.where(jnp.asarray(self.values) <= x, jnp.asarray(self.probs), 0.0), axis=-1)

    def differentiable_sample(self, key, shape=(), temperature: float = 1.0):
        """A Gumbel-softmax relaxation: the softmax weights times `values`, a smooth value
        between them, differentiable in `probs`; it tends to an exact draw as `temperature` -> 0."""
        w = _gumbel_softmax(key, jnp.log(jnp.asarray(self.probs)), shape, temperature)
        return w @ jnp.asarray(self.values)

    def to_scipy(self):
        return scipy.stats.rv_discrete(values=(np.asarray(self.values), np.asarray(self.probs)))


# ----------------------------------------------------------------------------- joint


def _cholesky(owner: str, name: str, matrix: np.ndarray) -> np.ndarray:
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f"{owner}: {name} must be a square matrix, got shape {matrix.shape}")
    if not np.allclose(matrix, matrix.T, atol=1e-12):
        raise ValueError(f"{owner}: {name} must be symmetric")
    try:
        return np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        raise ValueError(f"{owner}: {name} must be positive definite") from None


@dataclasses.dataclass(frozen=True)
class MultivariateNormal(Distribution):
    """N(means, cov); draws `(*shape, n_dim)`. `cdf` is SciPy's Genz quasi-Monte Carlo estimate."""

    means: Sequence[float]
    cov: Any
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)
    has_ppf = False
    joint = True

    def _check(self):
        m = np.asarray(self.means, dtype=float)
        c = np.asarray(self.cov, dtype=float)
        if m.ndim != 1:
            raise ValueError(f"MultivariateNormal: means must be 1-D, got shape {m.shape}")
        if c.shape != (m.size, m.size):
            raise ValueError(f"MultivariateNormal: cov must be {m.size}x{m.size} to match means, got {c.shape}")
        _cholesky("MultivariateNormal", "cov", c)

    @property
    def n_dim(self):
        return len(np.asarray(self.means))

    @property
    def _L(self):
        return np.linalg.cholesky(np.asarray(self.cov, dtype=float))

    def sample(self, key, shape=()):
        z = jax.random.normal(as_key(key), _shape(shape) + (self.n_dim,))
        return jnp.asarray(self.means, dtype=float) + z @ jnp.asarray(self._L).T

    def ppf(self, u):
        raise NotImplementedError("MultivariateNormal has no ppf (a joint distribution); samplers map the unit "
                                  "cube through from_unit(u) with u of shape (n, n_dim)")

    def from_unit(self, u):
        return np.asarray(self.means, dtype=float) + scipy.special.ndtri(np.asarray(u)) @ self._L.T

    def log_pdf(self, x):
        return jst.multivariate_normal.logpdf(jnp.asarray(x), jnp.asarray(self.means, dtype=float),
                                              jnp.asarray(self.cov, dtype=float))

    def cdf(self, x):
        return self.to_scipy().cdf(np.asarray(x, dtype=float))

    def to_scipy(self):
        return scipy.stats.multivariate_normal(np.asarray(self.means, dtype=float), np.asarray(self.cov, dtype=float))


@dataclasses.dataclass(frozen=True)
class CorrelatedMarginals(Distribution):
    """Scalar marginals joined by a Gaussian copula with correlation matrix `corr_matrix`.

    A draw is z ~ N(0, corr_matrix), u = Phi(z), x_i = marginals[i].ppf(u_i);
    every marginal needs a ppf."""

    marginals: Sequence[Distribution]
    corr_matrix: Any
    kind: DistributionKind = dataclasses.field(default="aleatoric", kw_only=True)
    has_ppf = False
    joint = True

    def _check(self):
        ms = tuple(self.marginals)
        if not ms:
            raise ValueError("CorrelatedMarginals: marginals must be a non-empty sequence of distributions")
        for i, m in enumerate(ms):
            if not isinstance(m, Distribution) or not m.has_ppf:
                raise ValueError(f"CorrelatedMarginals: marginals[{i}] ({type(m).__name__}) must be a scalar "
                                 "continuous distribution with a ppf")
        object.__setattr__(self, "marginals", ms)
        c = np.asarray(self.corr_matrix, dtype=float)
        if c.shape != (len(ms), len(ms)):
            raise ValueError(f"CorrelatedMarginals: corr_matrix must be {len(ms)}x{len(ms)}, got {c.shape}")
        if not np.allclose(np.diag(c), 1.0):
            raise ValueError("CorrelatedMarginals: corr_matrix must have ones on its diagonal")
        _cholesky("CorrelatedMarginals", "corr_matrix", c)

    @property
    def n_dim(self):
        return len(self.marginals)

    def sample(self, key, shape=()):
        z = jax.random.normal(as_key(key), _shape(shape) + (self.n_dim,))
        z = z @ jnp.asarray(np.linalg.cholesky(np.asarray(self.corr_matrix, dtype=float))).T
        u = jsp.ndtr(z)
        return jnp.stack([jnp.asarray(m.ppf(u[..., i])) for i, m in enumerate(self.marginals)], axis=-1)

    def ppf(self, u):
        raise NotImplementedError("CorrelatedMarginals has no ppf (a joint distribution); samplers map the unit "
                                  "cube through from_unit(u) with u of shape (n, n_dim)")

    def from_unit(self, u):
        L = np.linalg.cholesky(np.asarray(self.corr_matrix, dtype=float))
        z = scipy.special.ndtri(np.asarray(u)) @ L.T
        v = scipy.special.ndtr(z)
        return np.stack([np.asarray(m.ppf(v[..., i])) for i, m in enumerate(self.marginals)], axis=-1)

    def log_pdf(self, x):
        """Copula density times the marginal densities."""
        x = jnp.asarray(x)
        c = jnp.asarray(self.corr_matrix, dtype=float)
        u = jnp.stack([m.cdf(x[..., i]) for i, m in enumerate(self.marginals)], axis=-1)
        z = jsp.ndtri(u)
        quad = jnp.einsum("...i,ij,...j->...", z, jnp.linalg.inv(c) - jnp.eye(self.n_dim), z)
        log_copula = -0.5 * jnp.linalg.slogdet(c)[1] - 0.5 * quad
        return log_copula + sum(m.log_pdf(x[..., i]) for i, m in enumerate(self.marginals))

    def cdf(self, x):
        x = np.asarray(x, dtype=float)
        u = np.stack([np.asarray(m.cdf(x[..., i])) for i, m in enumerate(self.marginals)], axis=-1)
        z = scipy.special.ndtri(np.clip(u, 1e-300, 1 - 1e-16))
        return scipy.stats.multivariate_normal(np.zeros(self.n_dim), np.asarray(self.corr_matrix, dtype=float)).cdf(z)
