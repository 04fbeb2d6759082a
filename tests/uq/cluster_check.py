"""A local two-worker Dask cluster against the single-process run (a subprocess of the test: the workers
are spawned processes and the whole run is bounded by the test's timeout)."""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def build():
    from tests.uq.oscillator import make_oscillator

    return make_oscillator()


def main():
    import cloudpickle
    import numpy as np

    import tests.uq.oscillator
    from jaxonomy.uq.cluster import cluster_ensemble, local_cluster, local_ensemble

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    cloudpickle.register_pickle_by_value(tests.uq.oscillator)
    n = 40
    rng = np.random.default_rng(0)
    params = {"osc.k": rng.uniform(3.0, 5.0, n), "osc.c": rng.uniform(0.2, 0.6, n)}
    params["osc.c"][7] = -500.0  # this member diverges: reported, not dropped
    from tests.uq.oscillator import TIGHT

    opts = TIGHT.replace(max_steps=3000)
    kw = dict(chunk_size=8, options=opts, time_grid=np.linspace(0.0, 5.0, 11))
    ref = local_ensemble(build, (0.0, 5.0), params, **kw)
    with local_cluster(2) as client:
        callbacks = client.run(lambda dask_worker: sorted(dask_worker.periodic_callbacks))
        assert all("profile" not in names for names in callbacks.values()), callbacks  # the profiler is off
        res = cluster_ensemble(build, (0.0, 5.0), params, client=client, max_retries=1, timeout=300, **kw)
    assert res.n_tasks == 5 and len(set(res.workers)) == 2, res.workers
    assert list(res.failures) == [7] and list(ref.failures) == [7], (res.failures, ref.failures)
    a, b = res.outputs["x"], ref.outputs["x"]
    ok = np.arange(n) != 7
    assert np.all(np.isnan(a[7])) and np.array_equal(a[ok], b[ok]), "not bit-identical"
    print("CLUSTER OK", sorted(set(res.workers)))


if __name__ == "__main__":
    main()
