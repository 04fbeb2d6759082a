"""Random sources: samples drawn at sample times and held in between.

Every block draws its k-th sample from `jax.random.fold_in(jax.random.key(seed), k)`
(with an optional batch index folded in first), a pure function of the seed
and the sample counter held in the discrete state. So a run is reproducible
from its seed, and the seed is a dynamic parameter: `jax.vmap` over seeds, or a
batch over `"blk.seed"`, gives independent streams without recompiling.

Sample k is held over [t0 + k*dt, t0 + (k+1)*dt); sample 0 is already the
output at t0, before the first tick. With `seed=None` the seed is derived from
the block's name (crc32), so blocks of one diagram (whose names are unique)
draw different streams and a run never depends on what was built before.
"""

from __future__ import annotations

import math
import zlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import raise_block_error as _fail

__all__ = [
    "RandomNumber",
    "UniformRandomNumber",
    "WhiteNoise",
    "BandLimitedNoise",
    "PRBS",
    "PRBSLFSR",
    "RandomSource",
    "seed_from_key",
]

_REQUIRED = object()

# jax.random samplers whose `shape` is the output shape, with their parameters
# (defaults, or _REQUIRED). "normal" adds loc and scale on top of jax's sampler.
DISTRIBUTIONS: dict[str, dict[str, Any]] = {
    "normal": {"loc": 0.0, "scale": 1.0},
    "uniform": {"minval": 0.0, "maxval": 1.0},
    "exponential": {},
    "laplace": {},
    "logistic": {},
    "cauchy": {},
    "gumbel": {},
    "maxwell": {},
    "rademacher": {},
    "gamma": {"a": _REQUIRED},
    "loggamma": {"a": _REQUIRED},
    "beta": {"a": _REQUIRED, "b": _REQUIRED},
    "lognormal": {"sigma": 1.0},
    "truncated_normal": {"lower": _REQUIRED, "upper": _REQUIRED},
    "t": {"df": _REQUIRED},
    "chisquare": {"df": _REQUIRED},
    "f": {"dfnum": _REQUIRED, "dfden": _REQUIRED},
    "bernoulli": {"p": 0.5},
    "poisson": {"lam": _REQUIRED},
    "geometric": {"p": _REQUIRED},
    "binomial": {"n": _REQUIRED, "p": _REQUIRED},
    "rayleigh": {"scale": _REQUIRED},
    "weibull_min": {"scale": _REQUIRED, "concentration": _REQUIRED},
    "pareto": {"b": _REQUIRED},
    "triangular": {"left": _REQUIRED, "mode": _REQUIRED, "right": _REQUIRED},
    "wald": {"mean": _REQUIRED},
    "randint": {"minval": _REQUIRED, "maxval": _REQUIRED},
}
_NO_DTYPE = {"bernoulli"}
_INT_PARAMS = {"randint": ("minval", "maxval")}

# Maximal-length Fibonacci LFSR taps (exponents of a primitive polynomial over GF(2)).
LFSR_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7),
    11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1), 14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4),
    17: (17, 14), 18: (18, 11), 19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17), 25: (25, 22), 26: (26, 6, 2, 1), 27: (27, 5, 2, 1), 28: (28, 25), 29: (29, 27),
    30: (30, 6, 4, 1), 31: (31, 28), 32: (32, 22, 2, 1),
}


def seed_from_key(key) -> jax.Array:
    """An int64 seed drawn from a JAX PRNG key (typed or raw), usable under `jit`/`vmap`.

    ```python
    seeds = jax.vmap(seed_from_key)(jax.random.split(jax.random.key(0), 8))
    ```
    """
    return jax.random.bits(key, dtype=jnp.uint32).astype(jnp.int64)


class _RandomBlock(LeafSystem):
    """Shared plumbing: the sample period, the seed, the key of sample k."""

    def _declare_stream(self, period_name: str, period, seed, fold_in_batch_index: bool = False) -> float:
        try:
            dt = float(resolve(period))
        except (TypeError, ValueError):
            dt = float("nan")
        if not (dt > 0 and math.isfinite(dt)):
            _fail(self, f"{period_name}={period!r} must be positive and finite")
        self.declare_static_parameter(period_name, dt)
        self.declare_dynamic_parameter("seed", self._seed_value(seed), dtype=jnp.int64)
        self._fold_batch = bool(fold_in_batch_index)
        if self._fold_batch:
            self.declare_dynamic_parameter("batch_index", 0, dtype=jnp.int64)
        self.dt = dt
        return dt

    def _seed_value(self, seed) -> int:
        seed = resolve(seed)
        if seed is None:
            return zlib.crc32(self.name.encode()) & 0x7FFFFFFF
        if isinstance(seed, (jax.Array, np.ndarray)) and jnp.issubdtype(seed.dtype, jnp.integer) and seed.ndim == 0:
            return int(seed)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            _fail(self, f"seed={seed!r} must be an integer (or None to derive one from the block name)")
        return int(seed)

    def _shape(self, shape) -> tuple[int, ...]:
        try:
            out = tuple(int(s) for s in ((shape,) if np.ndim(shape) == 0 and shape != () else shape))
        except (TypeError, ValueError):
            _fail(self, f"shape={shape!r} must be a tuple of non-negative integers")
        if any(s < 0 for s in out):
            _fail(self, f"shape={shape!r} must be a tuple of non-negative integers")
        return out

    def _dtype(self, dtype):
        if dtype is None:
            return None
        try:
            return jnp.dtype(dtype)
        except TypeError:
            _fail(self, f"dtype={dtype!r} is not a dtype; use e.g. 'float64' or 'float32'")

    def _key(self, params: dict, k):
        key = jax.random.key(params["seed"])
        if self._fold_batch:
            key = jax.random.fold_in(key, jnp.asarray(params["batch_index"]).astype(jnp.uint32))
        return jax.random.fold_in(key, jnp.asarray(k).astype(jnp.uint32))

    def with_key(self, key) -> "_RandomBlock":
        """A copy of this block whose seed is drawn from the PRNG `key`."""
        return self.with_parameter("seed", seed_from_key(key))

    def with_seed(self, seed: int) -> "_RandomBlock":
        """A copy of this block with another seed."""
        return self.with_parameter("seed", seed)

    # Counter-based blocks: the discrete state counts ticks; the output is sample max(n - 1, 0).
    def _declare_counter_output(self) -> None:
        self.declare_discrete_state(default_value=0, dtype=jnp.int64)
        self.declare_periodic_update(lambda time, state, **p: state.discrete_state + 1, period=self.dt, offset=0.0)
        self.declare_output_port(self._counter_output, requires_inputs=False)

    def _counter_output(self, time, state, **params):
        k = jnp.maximum(state.discrete_state - 1, 0)
        return self._sample(self._key(params, k), params)

    def _sample(self, key, params):  # pragma: no cover - overridden
        raise NotImplementedError


def _declare_distribution(block: _RandomBlock, distribution: str, values: dict) -> tuple[str, tuple[str, ...]]:
    name = str(distribution).lower() if isinstance(distribution, str) else distribution
    if name not in DISTRIBUTIONS:
        _fail(block, f"distribution={distribution!r} is not one of {sorted(DISTRIBUTIONS)}")
    spec = DISTRIBUTIONS[name]
    unknown = sorted(set(values) - set(spec))
    if unknown:
        allowed = sorted(spec) or "none"
        _fail(block, f"distribution {name!r} has no parameter(s) {unknown}; its parameters are {allowed}")
    names = []
    for pname, default in spec.items():
        value = values.get(pname, default)
        if value is _REQUIRED:
            _fail(block, f"distribution {name!r} needs parameter '{pname}'")
        dtype = jnp.int64 if pname in _INT_PARAMS.get(name, ()) else None
        block.declare_dynamic_parameter(pname, value, dtype=dtype)
        names.append(pname)
    return name, tuple(names)


def _draw(distribution: str, names: tuple[str, ...], key, shape, dtype, params):
    kwargs = {n: params[n] for n in names}
    if distribution == "normal":
        return kwargs["loc"] + kwargs["scale"] * jax.random.normal(key, shape, dtype=dtype)
    fn = getattr(jax.random, distribution)
    if dtype is not None and distribution not in _NO_DTYPE:
        kwargs["dtype"] = dtype
    return fn(key, shape=shape, **kwargs)


_DIST_DOC = ParamDoc("Name of the jax.random sampler.", choices=tuple(sorted(DISTRIBUTIONS)))
_SEED_DOC = ParamDoc("Integer seed (dynamic: vmap or batch over it for independent streams); None derives one "
                     "from the block name.", type="int")
_SHAPE_DOC = ParamDoc("Shape of each sample.", type="array")
_BATCH_DOC = "Fold a dynamic 'batch_index' parameter (default 0) into the key, so a batch can share one seed."


@block_info(
    category="random",
    summary="Random samples from a jax.random distribution, drawn every dt and held.",
    description=(
        "Sample k is jax.random.<distribution>(fold_in(key(seed), k), shape, **distribution_parameters), held "
        "over [k*dt, (k+1)*dt). The distribution's parameters are keyword arguments (dynamic parameters), e.g. "
        "RandomNumber(0.1, 'uniform', minval=-1, maxval=1); 'normal' takes loc and scale. DISTRIBUTIONS lists "
        "every distribution with its parameters. RandomSource takes them as one dict (handier in a model spec)."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "distribution": _DIST_DOC,
        "seed": _SEED_DOC,
        "dtype": ParamDoc("Optional dtype of the samples.", type="str"),
        "shape": _SHAPE_DOC,
    },
    outputs=[PortDoc("out_0", "The held sample.", shape="shape")],
    differentiable=False,
    example="RandomNumber(0.1, 'normal', seed=3)",
    example_args={"dt": 0.1},
)
class RandomNumber(_RandomBlock):
    def __init__(self, dt, distribution="normal", seed=None, dtype=None, shape=(), **distribution_parameters):
        kwargs = {k: distribution_parameters.pop(k) for k in ("name", "ui_id") if k in distribution_parameters}
        super().__init__(**kwargs)
        self._declare_stream("dt", dt, seed)
        self.shape, self.dtype = self._shape(shape), self._dtype(dtype)
        self.distribution, self._names = _declare_distribution(self, distribution, distribution_parameters)
        self.declare_static_parameters(distribution=self.distribution, shape=self.shape)
        self._declare_counter_output()

    def _sample(self, key, params):
        return _draw(self.distribution, self._names, key, self.shape, self.dtype, params)


@block_info(
    category="random",
    summary="Random samples from a named distribution with a parameter dict, drawn every sample_time and held.",
    description=(
        "Like RandomNumber, with the distribution's parameters given as a dict: "
        "RandomSource(0.1, 'beta', params={'a': 2.0, 'b': 3.0}). Each entry becomes a dynamic parameter."
    ),
    parameters={
        "sample_time": ParamDoc("Sample period.", unit="s"),
        "distribution": _DIST_DOC,
        "params": ParamDoc("Parameters of the distribution, by name (see DISTRIBUTIONS).", type="dict"),
        "seed": _SEED_DOC,
        "shape": _SHAPE_DOC,
        "fold_in_batch_index": _BATCH_DOC,
        "dtype": ParamDoc("Optional dtype of the samples.", type="str"),
    },
    outputs=[PortDoc("out_0", "The held sample.", shape="shape")],
    differentiable=False,
    example="RandomSource(0.1, 'beta', params={'a': 2.0, 'b': 3.0}, seed=1)",
    example_args={"sample_time": 0.1},
)
class RandomSource(_RandomBlock):
    def __init__(self, sample_time, distribution="uniform", params=None, seed=None, shape=(),
                 fold_in_batch_index=False, dtype=None, **kwargs):
        super().__init__(**kwargs)
        self._declare_stream("sample_time", sample_time, seed, fold_in_batch_index)
        self.shape, self.dtype = self._shape(shape), self._dtype(dtype)
        if params is not None and not isinstance(params, dict):
            _fail(self, f"params={params!r} must be a dict of distribution parameters")
        self.distribution, self._names = _declare_distribution(self, distribution, dict(params or {}))
        self.declare_static_parameters(distribution=self.distribution, shape=self.shape)
        self._declare_counter_output()

    def _sample(self, key, params):
        return _draw(self.distribution, self._names, key, self.shape, self.dtype, params)


@block_info(
    category="random",
    summary="Uniform random samples on [low, high), drawn every sample_time and held.",
    description="Sample k is low + (high - low) * U_k with U_k ~ U[0, 1) from fold_in(key(seed), k).",
    parameters={
        "sample_time": ParamDoc("Sample period.", unit="s"),
        "low": "Lower bound (dynamic).",
        "high": "Upper bound (dynamic).",
        "seed": _SEED_DOC,
        "shape": _SHAPE_DOC,
        "fold_in_batch_index": _BATCH_DOC,
    },
    outputs=[PortDoc("out_0", "The held sample.", shape="shape")],
    differentiable=True,
    example="UniformRandomNumber(0.1, low=-1.0, high=1.0, seed=0)",
    example_args={"sample_time": 0.1},
)
class UniformRandomNumber(_RandomBlock):
    def __init__(self, sample_time, low=0.0, high=1.0, seed=None, shape=(), fold_in_batch_index=False, **kwargs):
        super().__init__(**kwargs)
        self._declare_stream("sample_time", sample_time, seed, fold_in_batch_index)
        self.shape = self._shape(shape)
        if np.ndim(resolve(low)) == 0 and np.ndim(resolve(high)) == 0 and float(resolve(high)) < float(resolve(low)):
            _fail(self, f"high={high!r} is below low={low!r}; swap them")
        self.declare_dynamic_parameter("low", low)
        self.declare_dynamic_parameter("high", high)
        self.declare_static_parameter("shape", self.shape)
        self._declare_counter_output()

    def _sample(self, key, params):
        u = jax.random.uniform(key, self.shape, dtype=jnp.float64)
        return params["low"] + (params["high"] - params["low"]) * u


@block_info(
    category="random",
    summary="Gaussian white noise, sampled every correlation_time.",
    description=(
        "Zero-order-held Gaussian samples every correlation_time. With convention='variance' (the default, "
        "as Jaxonomy 3.1) each sample is N(0, noise_power). With convention='psd' noise_power is a two-sided "
        "power spectral density and each sample is N(0, noise_power / correlation_time): the discrete "
        "approximation of white noise whose integral is a random walk with variance noise_power * t. "
        "The stream is generated num_samples samples per key: sample k is element "
        "k % num_samples of a draw from fold_in(key(seed), k // num_samples); num_samples changes which stream "
        "is drawn, never its statistics."
    ),
    parameters={
        "correlation_time": ParamDoc("Sample period (the noise is white up to about 1/(2*correlation_time)).",
                                     unit="s"),
        "noise_power": ParamDoc("Sample variance (convention='variance') or two-sided power spectral density "
                                "(convention='psd'); dynamic."),
        "convention": ParamDoc("What noise_power means: 'variance' (default) or 'psd'.",
                               choices=("variance", "psd")),
        "num_samples": ParamDoc("Samples generated per random key (>= 1).", type="int"),
        "seed": _SEED_DOC,
        "dtype": ParamDoc("Optional dtype of the samples.", type="str"),
        "shape": _SHAPE_DOC,
    },
    outputs=[PortDoc("out_0", "The held noise sample.", shape="shape")],
    differentiable=True,
    example="WhiteNoise(correlation_time=0.01, noise_power=0.5, seed=2)",
    example_args={"correlation_time": 0.01},
)
class WhiteNoise(_RandomBlock):
    def __init__(self, correlation_time, noise_power=1.0, num_samples=10, seed=None, dtype=None, shape=(),
                 convention="variance", **kwargs):
        super().__init__(**kwargs)
        convention = resolve(convention)
        if convention not in ("variance", "psd"):
            _fail(self, f"convention={convention!r} is not one of ('variance', 'psd'): 'variance' makes "
                        "noise_power the sample variance, 'psd' a power spectral density")
        self.convention = convention
        self._declare_stream("correlation_time", correlation_time, seed)
        self.shape, self.dtype = self._shape(shape), self._dtype(dtype)
        n = resolve(num_samples)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            _fail(self, f"num_samples={num_samples!r} must be a positive integer")
        self.num_samples = int(n)
        if np.ndim(resolve(noise_power)) == 0 and float(resolve(noise_power)) < 0:
            _fail(self, f"noise_power={noise_power!r} must be non-negative")
        self.declare_dynamic_parameter("noise_power", noise_power)
        self.declare_static_parameters(num_samples=self.num_samples, shape=self.shape, convention=convention)
        self._declare_counter_output()

    def _counter_output(self, time, state, **params):
        k = jnp.maximum(state.discrete_state - 1, 0)
        block = jax.random.normal(self._key(params, k // self.num_samples), (self.num_samples,) + self.shape,
                                  dtype=self.dtype or jnp.float64)
        variance = params["noise_power"] if self.convention == "variance" else params["noise_power"] / self.dt
        scale = jnp.sqrt(variance)
        return (scale * block[k % self.num_samples]).astype(self.dtype or jnp.float64)


class _NoiseState(NamedTuple):
    n: Any  # ticks so far
    z: Any  # unit-variance Gauss-Markov state after the latest tick


@block_info(
    category="random",
    summary="Band-limited (first-order Gauss-Markov) noise with correlation time tau.",
    description=(
        "A stationary Ornstein-Uhlenbeck process sampled exactly every sample_time: z_0 ~ N(0, 1), "
        "z_k = a z_{k-1} + sqrt(1 - a^2) w_k with a = exp(-sample_time/tau) and w_k ~ N(0, 1) from "
        "fold_in(key(seed), k); output mean + sigma * z_k, held. Its autocorrelation is "
        "sigma^2 exp(-|lag|/tau)."
    ),
    parameters={
        "sample_time": ParamDoc("Sample period.", unit="s"),
        "tau": ParamDoc("Correlation time (dynamic).", unit="s"),
        "sigma": "Standard deviation (dynamic).",
        "mean": "Mean (dynamic).",
        "seed": _SEED_DOC,
        "shape": _SHAPE_DOC,
        "fold_in_batch_index": _BATCH_DOC,
    },
    outputs=[PortDoc("out_0", "The held noise sample.", shape="shape")],
    differentiable=True,
    example="BandLimitedNoise(0.01, tau=0.2, sigma=0.5, seed=4)",
    example_args={"sample_time": 0.01},
)
class BandLimitedNoise(_RandomBlock):
    def __init__(self, sample_time, tau=1.0, sigma=1.0, mean=0.0, seed=None, shape=(), fold_in_batch_index=False,
                 **kwargs):
        super().__init__(**kwargs)
        self._declare_stream("sample_time", sample_time, seed, fold_in_batch_index)
        self.shape = self._shape(shape)
        if np.ndim(resolve(tau)) == 0 and not float(resolve(tau)) > 0:
            _fail(self, f"tau={tau!r} must be positive")
        if np.ndim(resolve(sigma)) == 0 and float(resolve(sigma)) < 0:
            _fail(self, f"sigma={sigma!r} must be non-negative")
        for name, value in (("tau", tau), ("sigma", sigma), ("mean", mean)):
            self.declare_dynamic_parameter(name, value)
        self.declare_static_parameter("shape", self.shape)
        self.declare_discrete_state(default_value=_NoiseState(jnp.asarray(0, jnp.int64),
                                                              jnp.zeros(self.shape, jnp.float64)))
        self.declare_periodic_update(self._update, period=self.dt, offset=0.0)
        self.declare_output_port(self._output, requires_inputs=False)

    def _w(self, params, k):
        return jax.random.normal(self._key(params, k), self.shape, dtype=jnp.float64)

    def _update(self, time, state, **params):
        n, z = state.discrete_state
        a = jnp.exp(-self.dt / params["tau"])
        z_next = jnp.where(n == 0, self._w(params, 0), a * z + jnp.sqrt(1.0 - a * a) * self._w(params, n))
        return _NoiseState(n + 1, z_next)

    def _output(self, time, state, **params):
        n, z = state.discrete_state
        z = jnp.where(n == 0, self._w(params, 0), z)
        return params["mean"] + params["sigma"] * z


@block_info(
    category="random",
    summary="Random binary sequence of +-amplitude, drawn every sample_time and held.",
    description="Sample k is +amplitude or -amplitude with probability 1/2 each, from fold_in(key(seed), k).",
    parameters={
        "sample_time": ParamDoc("Sample period.", unit="s"),
        "amplitude": "Level of the two values (dynamic).",
        "seed": _SEED_DOC,
        "fold_in_batch_index": _BATCH_DOC,
    },
    outputs=[PortDoc("out_0", "+amplitude or -amplitude.", shape="scalar")],
    differentiable=False,
    example="PRBS(0.1, amplitude=2.0, seed=5)",
    example_args={"sample_time": 0.1},
)
class PRBS(_RandomBlock):
    def __init__(self, sample_time, amplitude=1.0, seed=None, fold_in_batch_index=False, **kwargs):
        super().__init__(**kwargs)
        self._declare_stream("sample_time", sample_time, seed, fold_in_batch_index)
        self.declare_dynamic_parameter("amplitude", amplitude)
        self._declare_counter_output()

    def _sample(self, key, params):
        return jnp.where(jax.random.bernoulli(key), params["amplitude"], -params["amplitude"])


class _LfsrState(NamedTuple):
    n: Any  # ticks so far
    register: Any  # the register after the latest tick


@block_info(
    category="random",
    summary="Maximal-length pseudo-random binary sequence from a linear-feedback shift register.",
    description=(
        "A Fibonacci LFSR of register_length bits with the primitive taps in LFSR_TAPS: with the register r "
        "holding bits s_j ... s_{j+n-1} (s_j in the least significant bit), each sample outputs "
        "amplitude * (2 s_j - 1) and shifts in s_{j+n} = XOR of s_{j+n-t} over the taps t. The sequence repeats "
        "every 2**register_length - 1 samples. seed is the initial register (dynamic, non-zero)."
    ),
    parameters={
        "sample_time": ParamDoc("Sample period.", unit="s"),
        "amplitude": "Level of the two values (dynamic).",
        "register_length": ParamDoc("Number of register bits.", choices=tuple(sorted(LFSR_TAPS)), type="int"),
        "seed": ParamDoc("Initial register contents, in [1, 2**register_length - 1] (dynamic).", type="int"),
    },
    outputs=[PortDoc("out_0", "+amplitude or -amplitude.", shape="scalar")],
    differentiable=False,
    example="PRBSLFSR(0.1, register_length=7, seed=1)",
    example_args={"sample_time": 0.1},
)
class PRBSLFSR(_RandomBlock):
    def __init__(self, sample_time, amplitude=1.0, register_length=15, seed=1, **kwargs):
        super().__init__(**kwargs)
        n = resolve(register_length)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) not in LFSR_TAPS:
            _fail(self, f"register_length={register_length!r} must be an integer in [{min(LFSR_TAPS)}, "
                        f"{max(LFSR_TAPS)}]")
        self.register_length = int(n)
        seed_value = resolve(seed)
        if isinstance(seed_value, bool) or not isinstance(seed_value, (int, np.integer)) or not (
                1 <= int(seed_value) < 2 ** self.register_length):
            _fail(self, f"seed={seed!r} must be an integer in [1, {2 ** self.register_length - 1}] (the initial "
                        "register; zero would lock the register)")
        self._declare_stream("sample_time", sample_time, int(seed_value))
        self.declare_dynamic_parameter("amplitude", amplitude)
        self.declare_static_parameter("register_length", self.register_length)
        self._mask = sum(1 << (self.register_length - t) for t in LFSR_TAPS[self.register_length])
        self.declare_discrete_state(default_value=_LfsrState(jnp.asarray(0, jnp.int64),
                                                             jnp.asarray(int(seed_value), jnp.int64)))
        self.declare_periodic_update(self._update, period=self.dt, offset=0.0)
        self.declare_output_port(self._output, requires_inputs=False)

    def _shift(self, register):
        feedback = jax.lax.population_count(register & self._mask) & 1
        return (register >> 1) | (feedback << (self.register_length - 1))

    def _current(self, state, params):
        n, register = state.discrete_state
        return jnp.where(n == 0, params["seed"], register)

    def _update(self, time, state, **params):
        n, register = state.discrete_state
        return _LfsrState(n + 1, jnp.where(n == 0, params["seed"], self._shift(register)))

    def _output(self, time, state, **params):
        bit = self._current(state, params) & 1
        return jnp.where(bit == 1, params["amplitude"], -params["amplitude"])
