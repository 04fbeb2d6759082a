"""A host chunk returns one float64 array (`simulation/host_output.py`); every
dtype a state or recorded signal may have must come back exactly, over chunks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.simulation.host_output import Flat64

INT64 = np.iinfo(np.int64)
UINT64 = np.iinfo(np.uint64)

CASES = [
    np.array([0.0, -1.5, np.inf, np.nan, 5e-324, -0.0]),  # float64, a subnormal and a signed zero
    np.array([[1.25, -3.0]], dtype=np.float32),
    np.array([0, 1, -1, INT64.max, INT64.min, 2**53 + 1, -(2**40) - 7], dtype=np.int64),
    np.array([0, 1, UINT64.max, 2**63, 2**63 - 1], dtype=np.uint64),
    np.array([-(2**31), 2**31 - 1, 7], dtype=np.int32),
    np.array([0, 255], dtype=np.uint8),
    np.array([True, False, True]),
    np.array(3, dtype=np.int64),  # 0-d
    np.array([1 + 2j, -0.5j], dtype=np.complex128),
    np.array([3 - 1j], dtype=np.complex64),
    np.zeros((0, 2)),
]


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)  # NaN equals NaN here


def test_every_dtype_round_trips_through_the_vector_on_the_host_and_in_jit():
    layout = Flat64(CASES)
    vec = jax.jit(layout.encode)([jnp.asarray(a) for a in CASES])
    assert vec.dtype == jnp.float64 and vec.shape == (layout.size,)
    host = np.asarray(vec)
    for k, a in enumerate(CASES):
        _same(layout.read(host, k), a)
    back = jax.jit(layout.decode)(vec)
    for a, b in zip(CASES, back):
        _same(np.asarray(b), a)


def test_reading_the_first_rows_only():
    rows = np.arange(12, dtype=np.int64).reshape(6, 2) - 5
    layout = Flat64([rows, np.arange(6.0)])
    host = np.asarray(jax.jit(layout.encode)([jnp.asarray(rows), jnp.arange(6.0)]))
    _same(layout.read(host, 0, 4), rows[:4])
    _same(layout.read(host, 1, 2), np.arange(2.0))


def test_an_unsupported_dtype_is_refused_with_its_name():
    key = jax.random.key(0)
    with pytest.raises(TypeError, match="key"):
        Flat64([key])


class Counter(jx.LeafSystem):
    """dx/dt = -x beside a periodic update of discrete states of many dtypes."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([1.0]), ode=lambda t, s: -s.continuous_state)
        self.declare_discrete_state(default_value={
            "big": jnp.asarray(2**62, jnp.int64), "flag": jnp.asarray(False), "half": jnp.asarray(1.0, jnp.float32),
            "small": jnp.asarray(0, jnp.int32)}, as_array=False)
        self.declare_periodic_update(self._update, period=0.1, offset=0.1)
        self.declare_output_port(lambda t, s: s.discrete_state["big"], requires_inputs=False, name="big")
        self.declare_output_port(lambda t, s: s.discrete_state["flag"], requires_inputs=False, name="flag")
        self.declare_continuous_state_output(name="x")

    def _update(self, t, s):
        d = s.discrete_state
        return {"big": d["big"] + 3, "flag": ~d["flag"], "half": d["half"] * jnp.float32(0.5),
                "small": d["small"] - 1}


@pytest.mark.parametrize("buffer_length", [None, 8])
def test_states_and_signals_of_every_dtype_come_back_exactly_over_chunks(buffer_length):
    blk = Counter()
    rec = {name: blk.get_output_port(name) for name in ("big", "flag", "x")}
    res = jx.simulate(blk, blk.create_context(), (0.0, 1.05), recorded_signals=rec,
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12, buffer_length=buffer_length))
    d = res.context.discrete_state
    assert d["big"].dtype == np.int64 and int(d["big"]) == 2**62 + 30
    assert d["flag"].dtype == np.bool_ and bool(d["flag"]) is False
    assert d["half"].dtype == np.float32 and float(d["half"]) == 2.0**-10
    assert d["small"].dtype == np.int32 and int(d["small"]) == -10
    x = np.asarray(res.context.continuous_state)
    assert x == pytest.approx(np.exp(-1.05), rel=1e-9)
    # The recorded rows: every update appears twice (before and after), values exact.
    assert res.outputs["big"].dtype == np.int64 and res.outputs["flag"].dtype == np.bool_
    ticks = np.isclose(res.time[:, None], 0.1 * np.arange(1, 11)[None, :], atol=1e-12).any(axis=1)
    after = res.outputs["big"][ticks][1::2]
    np.testing.assert_array_equal(after, 2**62 + 3 * np.arange(1, 11))
    np.testing.assert_allclose(res.outputs["x"][:, 0], np.exp(-res.time), rtol=1e-8)
    assert res.stats.events == 0 and res.stats.major_steps >= 10


def test_a_run_of_many_chunks_compiles_one_program():
    """The first chunk and the next ones are one program (`Program.host_entry`):
    a long run pays one compilation, as a short one does."""
    from jaxonomy.simulation.simulator import compile_count

    blk = Counter()
    rec = {"x": blk.get_output_port("x")}
    opts = jx.SimulatorOptions(rtol=1e-10, atol=1e-12, buffer_length=8)
    res = jx.simulate(blk, blk.create_context(), (0.0, 1.05), recorded_signals=rec, options=opts)
    assert len(res.time) > 3 * 8  # several chunks
    assert compile_count(blk) == 1
    np.testing.assert_allclose(res.outputs["x"][:, 0], np.exp(-res.time), rtol=1e-8)
