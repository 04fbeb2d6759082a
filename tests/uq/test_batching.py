"""chunked_runner: chunks of one shape give the single batch's results; failures named by batch index."""

from __future__ import annotations

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import SimulationError
from jaxonomy.uq import Uniform, chunked_runner, sobol_indices

from .oscillator import TIGHT, make_oscillator, x_closed_form

T = 5.0
GRID = np.array([0.0, T])


def _batch(n, seed=0):
    rng = np.random.default_rng(seed)
    return {"osc.k": rng.uniform(3, 5, n), "osc.c": rng.uniform(0.2, 0.6, n)}


def test_chunks_equal_one_batch_and_the_closed_form():
    diagram, rec = make_oscillator()
    p = _batch(10)
    one = jx.simulate_batch(diagram, (0.0, T), p, TIGHT, rec, time_grid=GRID)
    chunked = chunked_runner(4, time_grid=GRID)(diagram, (0.0, T), p, options=TIGHT, recorded_signals=rec)
    assert chunked.outputs["x"].shape == (10, 2, 2) and chunked.final_time.shape == (10,)
    np.testing.assert_array_equal(chunked.outputs["x"], one.outputs["x"])  # 4 + 4 + 2 (padded) members
    np.testing.assert_allclose(chunked.outputs["x"][:, -1, 0], x_closed_form(T, p["osc.k"], p["osc.c"]), atol=1e-8)
    dists = {"osc.k": Uniform(3.0, 5.0), "osc.c": Uniform(0.2, 0.6)}
    kw = dict(n_samples=16, recorded_signals=rec, options=TIGHT, key=1)
    qoi = lambda r: r.outputs["x"][:, -1, 0]  # noqa: E731
    assert sobol_indices(diagram, (0.0, T), dists, qoi, batch_runner=chunked_runner(24, time_grid=GRID), **kw) == \
        sobol_indices(diagram, (0.0, T), dists, qoi, batch_runner=chunked_runner(64, time_grid=GRID), **kw)


def test_failures_are_named_by_their_index_in_the_whole_batch():
    diagram, rec = make_oscillator()
    p = _batch(10)
    p["osc.c"][6] = -500.0  # grows like exp(250 t): the step budget runs out
    with pytest.raises(SimulationError, match=r"1 of 10 runs failed \(member 6: "):
        chunked_runner(4, time_grid=GRID)(diagram, (0.0, T), p, options=TIGHT.replace(max_steps=3000),
                                          recorded_signals=rec)
    with pytest.raises(ValueError, match="chunked_runner: chunk_size must be an integer >= 1"):
        chunked_runner(0)
