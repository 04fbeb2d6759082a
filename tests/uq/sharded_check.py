"""Run in a subprocess with 4 host devices: sharded batches against the single-device run."""

from __future__ import annotations

import os
import sys

os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import jaxonomy as jx  # noqa: E402
from jaxonomy.uq import Uniform, propagate_uncertainty, sobol_indices  # noqa: E402
from jaxonomy.uq.sharding import sharded_simulate_batch  # noqa: E402
from tests.uq.oscillator import TIGHT, make_oscillator  # noqa: E402

assert len(jax.local_devices()) == 4, jax.local_devices()
diagram, rec = make_oscillator()
grid = np.linspace(0.0, 5.0, 11)
# Every batch below has 12 members (10 padded to 12, Saltelli's 3 x (2 + 2), chunks of 12): two compilations.
params = {"osc.k": np.linspace(3.0, 5.0, 12), "osc.c": np.linspace(0.2, 0.6, 12)}
one = jx.simulate_batch(diagram, (0.0, 5.0), params, options=TIGHT, recorded_signals=rec, time_grid=grid)
placed = sharded_simulate_batch(diagram, (0.0, 5.0), params, options=TIGHT, recorded_signals=rec, time_grid=grid)
assert len(jax.tree_util.tree_leaves(placed.final_states)[0].sharding.device_set) == 4
np.testing.assert_allclose(placed.outputs["x"], one.outputs["x"], rtol=0, atol=1e-13)
ten = {k: v[:10] for k, v in params.items()}
padded = sharded_simulate_batch(diagram, (0.0, 5.0), ten, options=TIGHT, recorded_signals=rec, time_grid=grid)
assert padded.outputs["x"].shape == (10, 11, 2)
np.testing.assert_allclose(padded.outputs["x"], one.outputs["x"][:10], rtol=0, atol=1e-13)

dists = {"osc.k": Uniform(3.0, 5.0), "osc.c": Uniform(0.2, 0.6)}
kw = dict(n_samples=3, key=1, options=TIGHT, recorded_signals=rec)
qoi = lambda r: r.outputs["x"][:, -1, 0]  # noqa: E731
s1 = sobol_indices(diagram, (0.0, 5.0), dists, qoi, **kw)
s4 = sobol_indices(diagram, (0.0, 5.0), dists, qoi, batch_runner=sharded_simulate_batch, **kw)
for name in dists:
    for key in ("first_order", "total_order"):
        assert abs(s1[name][key] - s4[name][key]) < 1e-12, (s1, s4)
kw = dict(key=2, options=TIGHT, time_grid=grid, chunk_size=12)
p1 = propagate_uncertainty(diagram, (0.0, 5.0), dists, 20, rec, **kw)
p4 = propagate_uncertainty(diagram, (0.0, 5.0), dists, 20, rec, batch_runner=sharded_simulate_batch, **kw)
np.testing.assert_allclose(p4.mean["x"], p1.mean["x"], rtol=0, atol=1e-13)
np.testing.assert_allclose(p4.std["x"], p1.std["x"], rtol=0, atol=1e-13)
print("SHARDED OK")
