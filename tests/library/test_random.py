"""Random sources: reproducible, independent across seeds, right statistics.

Statistical tolerances are 5 standard errors of the estimate (a false failure
has probability below 1e-6 per check), with fixed seeds so the suite is
deterministic.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.framework.plan import get_plan
from jaxonomy.library import random as R

DT = 0.1
T_END = 0.95  # ticks at 0, 0.1, ..., 0.9: ten samples per block
OPTS = jx.SimulatorOptions(max_minor_step_size=0.04)


def _samples(res, name, dt=DT, t_end=T_END):
    """The held value after each tick, one row per tick time."""
    t, y = res.time, res.outputs[name]
    ticks = np.arange(0.0, t_end, dt)
    out = []
    for tk in ticks:
        rows = np.flatnonzero(np.isclose(t, tk, rtol=0, atol=1e-12))
        out.append(y[rows[-1]])
    return np.asarray(out)


class _Integrate(jx.LeafSystem):
    """x' = u, test-local."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=0.0, ode=lambda t, s, u, **p: u)
        self.declare_continuous_state_output()


def _build():
    b = jx.DiagramBuilder()
    blocks = [
        R.RandomNumber(DT, "normal", seed=11, shape=(2000,), loc=1.0, scale=0.5, name="normal"),
        R.RandomNumber(DT, "uniform", seed=12, shape=(2000,), minval=-2.0, maxval=4.0, name="uniform_rn"),
        R.UniformRandomNumber(DT, low=-1.0, high=3.0, seed=13, shape=(2000,), name="uniform"),
        R.WhiteNoise(DT, noise_power=0.2, num_samples=4, seed=14, shape=(2000,), convention="psd", name="white"),
        R.RandomSource(DT, "beta", params={"a": 2.0, "b": 3.0}, seed=15, shape=(2000,), name="beta"),
        R.PRBS(DT, amplitude=2.0, seed=16, name="prbs"),
        R.PRBSLFSR(DT, amplitude=1.5, register_length=7, seed=1, name="lfsr"),
        R.BandLimitedNoise(DT, tau=0.3, sigma=2.0, mean=0.5, seed=17, shape=(2000,), name="blnoise"),
        R.RandomNumber(DT, "randint", seed=18, shape=(2000,), minval=0, maxval=5, name="randint"),
    ]
    for blk in blocks:
        b.add(blk)
    integ = b.add(_Integrate(name="int_prbs"))
    b.connect(blocks[5].output_ports[0], integ.input_ports[0])
    diagram = b.build()
    rec = {blk.name: blk.output_ports[0] for blk in blocks}
    rec["int_prbs"] = integ.output_ports[0]
    return diagram, rec


@pytest.fixture(scope="module")
def run():
    diagram, rec = _build()
    ctx = diagram.create_context()
    res = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=rec, options=OPTS)
    return diagram, rec, res


def _close(estimate, expected, stderr, what):
    assert abs(estimate - expected) < 5 * stderr, f"{what}: {estimate} vs {expected} (5 se = {5 * stderr})"


def test_samples_are_held_between_ticks_and_match_the_keying_scheme(run):
    diagram, _, res = run
    t = res.time
    for name in ("uniform", "prbs", "blnoise", "lfsr"):
        y = res.outputs[name]
        for k in range(10):
            inside = (t > k * DT + 1e-12) & (t < (k + 1) * DT - 1e-12)
            assert inside.sum() >= 2
            assert np.all(y[inside] == y[inside][0]), (name, k)
    # Integral of the held PRBS: exact only if the solver stops at every tick.
    expected = DT * _samples(res, "prbs")[:-1].sum() + (T_END - 0.9) * _samples(res, "prbs")[-1]
    assert abs(res.outputs["int_prbs"][-1] - expected) < 1e-12
    y = res.outputs["uniform"]
    s = _samples(res, "uniform")
    key = jax.random.key(13)
    for k in range(10):
        u = jax.random.uniform(jax.random.fold_in(key, k), (2000,))
        np.testing.assert_allclose(s[k], -1.0 + 4.0 * np.asarray(u), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(y[0], s[0])  # sample 0 is the output at t0, before the first tick


def test_moments_match_the_distributions(run):
    _, _, res = run
    n = 10 * 2000
    x = _samples(res, "normal").ravel()
    _close(x.mean(), 1.0, 0.5 / np.sqrt(n), "normal mean")
    _close(x.var(), 0.25, 0.25 * np.sqrt(2 / n), "normal variance")
    for name, lo, hi in (("uniform_rn", -2.0, 4.0), ("uniform", -1.0, 3.0)):
        x = _samples(res, name).ravel()
        assert x.min() >= lo and x.max() < hi
        var = (hi - lo) ** 2 / 12
        _close(x.mean(), (lo + hi) / 2, np.sqrt(var / n), f"{name} mean")
        _close(x.var(), var, var * np.sqrt(0.8 / n), f"{name} variance")  # excess kurtosis -1.2
    x = _samples(res, "white").ravel()
    _close(x.mean(), 0.0, np.sqrt(0.2 / DT / n), "white-noise mean")
    _close(x.var(), 0.2 / DT, 0.2 / DT * np.sqrt(2 / n), "white-noise variance = PSD / dt")
    x = _samples(res, "beta").ravel()
    a, b = 2.0, 3.0
    var = a * b / ((a + b) ** 2 * (a + b + 1))
    _close(x.mean(), a / (a + b), np.sqrt(var / n), "beta mean")
    x = _samples(res, "randint").ravel()
    assert set(np.unique(x)) == {0, 1, 2, 3, 4}
    _close(x.mean(), 2.0, np.sqrt(2.0 / n), "randint mean")
    assert set(np.unique(_samples(res, "prbs"))) <= {-2.0, 2.0}


def test_band_limited_noise_has_the_gauss_markov_autocorrelation(run):
    _, _, res = run
    z = (_samples(res, "blnoise") - 0.5) / 2.0  # (10, 2000): unit-variance channels
    n = z.size
    _close(z.mean(), 0.0, np.sqrt(1 / n * (1 + np.exp(-DT / 0.3)) / (1 - np.exp(-DT / 0.3))), "mean")
    _close(z.var(), 1.0, np.sqrt(2 / n) * 3, "variance")  # samples are correlated: widen by 3
    for lag in (1, 3):
        rho = np.mean(z[lag:] * z[:-lag]) / np.mean(z * z)
        _close(rho, np.exp(-lag * DT / 0.3), np.sqrt(1 / (z[lag:].size)) * 2, f"autocorrelation at lag {lag}")


def _lfsr_reference(n, taps, seed, count):
    """An independent NumPy LFSR: a list of bits, s[j + n] = XOR of s[j + n - t] over the taps."""
    bits = [(seed >> i) & 1 for i in range(n)]
    out = []
    for _ in range(count):
        out.append(bits[0])
        new = 0
        for t in taps:
            new ^= bits[n - t]
        bits = bits[1:] + [new]
    return np.asarray(out)


def test_lfsr_matches_numpy_reference_and_has_maximal_period(run):
    _, _, res = run
    ref = _lfsr_reference(7, (7, 6), 1, 10)
    np.testing.assert_array_equal(_samples(res, "lfsr"), np.where(ref == 1, 1.5, -1.5))
    for n in (3, 5, 7, 10):
        seq = _lfsr_reference(n, R.LFSR_TAPS[n], 1, 2 * (2**n - 1))
        period = 2**n - 1
        np.testing.assert_array_equal(seq[:period], seq[period:])
        assert all(not np.array_equal(seq[:period], np.roll(seq[:period], s)) for s in range(1, period))
        assert seq[:period].sum() == 2 ** (n - 1)  # a maximal sequence has one more 1 than 0s
    # A long register from another seed, 300 samples through a fresh block, t0 = 0.
    blk = R.PRBSLFSR(0.01, register_length=15, seed=12345)
    r = jx.simulate(blk, blk.create_context(), (0.0, 2.995), recorded_signals={"y": blk.output_ports[0]})
    got = _samples(r, "y", dt=0.01, t_end=2.995)
    ref = _lfsr_reference(15, (15, 14), 12345, len(got))
    np.testing.assert_array_equal(got, np.where(ref == 1, 1.0, -1.0))


def test_reproducible_and_a_new_seed_reuses_the_program(run):
    diagram, rec, res = run
    ctx = diagram.create_context()
    again = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=rec, options=OPTS)
    for name in rec:
        np.testing.assert_array_equal(again.outputs[name], res.outputs[name])
    programs = set(diagram._plan_cache)
    ctx[diagram["uniform"].system_id].parameters["seed"] = 99
    other = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=rec, options=OPTS)
    assert set(diagram._plan_cache) == programs
    assert not np.allclose(_samples(other, "uniform"), _samples(res, "uniform"))
    np.testing.assert_array_equal(other.outputs["normal"], res.outputs["normal"])


@pytest.mark.slow
def test_vmapped_seeds_give_independent_streams():
    blk = R.UniformRandomNumber(DT, seed=0, shape=(100,), name="u")
    noise = R.BandLimitedNoise(DT, tau=0.2, seed=0, shape=(100,), name="bl")
    b = jx.DiagramBuilder()
    b.add(blk, noise)
    diagram = b.build()
    base = diagram.create_context()
    opts = jx.SimulatorOptions(buffer_length=64)

    def run(seed):
        ctx = base
        ctx[blk.system_id].parameters["seed"] = seed
        ctx[noise.system_id].parameters["seed"] = seed
        r = jx.simulate(diagram, ctx, (0.0, 0.55), options=opts,
                        recorded_signals={"u": blk.output_ports[0], "bl": noise.output_ports[0]})
        return r.outputs["u"][-1], r.outputs["bl"][-1]

    seeds = jnp.arange(12, dtype=jnp.int64)
    u, bl = jax.vmap(run)(seeds)
    for x in (np.asarray(u), np.asarray(bl)):
        c = np.corrcoef(x)
        off = c[~np.eye(len(c), dtype=bool)]
        assert np.max(np.abs(off)) < 5 / np.sqrt(x.shape[1]), np.max(np.abs(off))
    # And the same seed twice gives the same stream.
    u2, _ = jax.vmap(run)(jnp.asarray([3, 3], dtype=jnp.int64))
    np.testing.assert_array_equal(u2[0], u2[1])
    np.testing.assert_array_equal(u2[0], u[3])


def test_simulate_batch_over_seeds_gives_independent_streams():
    b = jx.DiagramBuilder()
    blk = b.add(R.UniformRandomNumber(DT, shape=(100,), name="u"))
    diagram = b.build()
    seeds = jnp.arange(10, 20)
    res = jx.simulate_batch(diagram, (0.0, 0.55), param_batches={"u.seed": seeds},
                            recorded_signals={"u": blk.output_ports[0]})
    last = np.asarray(res.outputs["u"][:, -1, :])  # sample 5 of each member
    c = np.corrcoef(last)
    assert np.max(np.abs(c[~np.eye(len(c), dtype=bool)])) < 5 / np.sqrt(100)
    single = jx.simulate(diagram, diagram.create_context(), (0.0, 0.55), recorded_signals={"u": blk.output_ports[0]})
    assert not np.array_equal(single.outputs["u"][-1], last[0])  # the default seed is not 10
    ctx = diagram.create_context()
    ctx[blk.system_id].parameters["seed"] = 13
    single = jx.simulate(diagram, ctx, (0.0, 0.55), recorded_signals={"u": blk.output_ports[0]})
    np.testing.assert_array_equal(single.outputs["u"][-1], last[3])


def test_seed_helpers_batch_index_and_default_seeds():
    keys = jax.random.split(jax.random.key(0), 4)
    seeds = jax.vmap(R.seed_from_key)(keys)
    assert seeds.dtype == jnp.int64 and len(set(np.asarray(seeds).tolist())) == 4
    blk = R.PRBS(DT, seed=1, fold_in_batch_index=True)
    assert blk.with_key(keys[1]).get_parameter("seed") == seeds[1]
    assert blk.with_seed(5).get_parameter("seed") == 5
    plan = get_plan(blk)
    ctx = blk.create_context()

    def sample(params, k):
        state = ctx.state.with_discrete_state(jnp.asarray(k + 1))
        return plan.outputs(0.0, (state,), (params,), (), [(0, 0)])[0]

    ks = jnp.arange(64)
    s0 = jax.vmap(lambda k: sample(dict(ctx.parameters), k))(ks)
    s1 = jax.vmap(lambda k: sample({**ctx.parameters, "batch_index": jnp.asarray(1)}, k))(ks)
    assert not np.array_equal(s0, s1)
    # seed=None: derived from the name, so it is reproducible and differs between names.
    a1, a2, b1 = R.PRBS(DT, name="a"), R.PRBS(DT, name="a"), R.PRBS(DT, name="b")
    assert a1.get_parameter("seed") == a2.get_parameter("seed") != b1.get_parameter("seed")


@pytest.mark.parametrize("block, name", [
    (R.UniformRandomNumber(DT, low=-1.0, high=2.0, seed=3, shape=(3,)), "high"),
    (R.UniformRandomNumber(DT, low=-1.0, high=2.0, seed=3, shape=(3,)), "low"),
    (R.WhiteNoise(DT, noise_power=0.3, seed=3, shape=(3,)), "noise_power"),
    (R.BandLimitedNoise(DT, tau=0.5, sigma=1.5, mean=0.2, seed=3, shape=(3,)), "sigma"),
    (R.RandomNumber(DT, "normal", seed=3, shape=(3,), loc=0.5, scale=2.0), "scale"),
])
def test_gradients_wrt_distribution_parameters(block, name):
    plan = get_plan(block)
    ctx = block.create_context()
    state = ctx.state.with_discrete_state(jax.tree_util.tree_map(lambda a: a, ctx.state.discrete_state))

    def f(x):
        params = {**ctx.parameters, name: x}
        return jnp.sum(plan.outputs(0.0, (state,), (params,), (), [(0, 0)])[0] * jnp.arange(1.0, 4.0))

    x0 = ctx.parameters[name]
    fd = (f(x0 + 1e-6) - f(x0 - 1e-6)) / 2e-6
    assert abs(jax.grad(f)(x0) - fd) < 1e-6 * max(1.0, abs(fd))


@pytest.mark.parametrize("make, needle", [
    (lambda: R.RandomNumber(0.0, name="r"), "RandomNumber 'r': dt=0.0"),
    (lambda: R.RandomNumber(DT, "zipf", name="r"), "RandomNumber 'r': distribution='zipf'"),
    (lambda: R.RandomNumber(DT, "gamma", name="r"), "RandomNumber 'r': distribution 'gamma' needs parameter 'a'"),
    (lambda: R.RandomNumber(DT, "normal", mu=1.0, name="r"), "RandomNumber 'r': distribution 'normal' has no"),
    (lambda: R.RandomNumber(DT, seed=1.5, name="r"), "RandomNumber 'r': seed=1.5"),
    (lambda: R.RandomNumber(DT, dtype="float99", name="r"), "RandomNumber 'r': dtype='float99'"),
    (lambda: R.RandomNumber(DT, shape=(-1,), name="r"), "RandomNumber 'r': shape=(-1,)"),
    (lambda: R.RandomSource(DT, params=[1, 2], name="s"), "RandomSource 's': params=[1, 2]"),
    (lambda: R.UniformRandomNumber(-1.0, name="u"), "UniformRandomNumber 'u': sample_time=-1.0"),
    (lambda: R.UniformRandomNumber(DT, low=2.0, high=1.0, name="u"), "UniformRandomNumber 'u': high=1.0"),
    (lambda: R.WhiteNoise(DT, num_samples=0, name="w"), "WhiteNoise 'w': num_samples=0"),
    (lambda: R.WhiteNoise(DT, noise_power=-1.0, name="w"), "WhiteNoise 'w': noise_power=-1.0"),
    (lambda: R.BandLimitedNoise(DT, tau=0.0, name="b"), "BandLimitedNoise 'b': tau=0.0"),
    (lambda: R.BandLimitedNoise(DT, sigma=-1.0, name="b"), "BandLimitedNoise 'b': sigma=-1.0"),
    (lambda: R.PRBSLFSR(DT, register_length=40, name="l"), "PRBSLFSR 'l': register_length=40"),
    (lambda: R.PRBSLFSR(DT, register_length=4, seed=0, name="l"), "PRBSLFSR 'l': seed=0"),
    (lambda: R.PRBSLFSR(DT, register_length=4, seed=16, name="l"), "PRBSLFSR 'l': seed=16"),
])
def test_validation_messages_name_block_and_parameter(make, needle):
    with pytest.raises(ParameterError) as err:
        make()
    assert needle in str(err.value)


def test_blocks_construct_from_metadata_examples():
    from jaxonomy.library import catalog

    blocks = catalog("random")
    names = [n for n in R.__all__ if isinstance(getattr(R, n), type)]
    assert set(names) <= set(blocks)
    for name in names:
        info = blocks[name]
        block = info.cls(**info.example_args)
        assert len(block.output_ports) == len(info.outputs) and not block.input_ports
        eval(info.example, vars(R))
