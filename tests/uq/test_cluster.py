"""Ensembles on a local two-worker Dask cluster (started and stopped by the check script)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from jaxonomy.uq.cluster import local_ensemble

from .oscillator import TIGHT, make_oscillator, x_closed_form


@pytest.mark.slow  # about 1-2.5 min here: two worker processes each import JAX and compile
def test_two_worker_cluster_is_bit_identical_to_one_process():
    pytest.importorskip("distributed")
    script = os.path.join(os.path.dirname(__file__), "cluster_check.py")
    out = subprocess.run([sys.executable, script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and "CLUSTER OK" in out.stdout, (out.stdout[-2000:], out.stderr[-4000:])


def test_local_ensemble_against_closed_form_and_errors():
    params = {"osc.k": np.array([3.0, 4.0, 5.0]), "osc.c": np.array([0.2, 0.4, 0.6])}
    res = local_ensemble(make_oscillator, (0.0, 2.0), params, chunk_size=2, options=TIGHT,
                         time_grid=np.array([0.0, 2.0]))
    assert res.n_tasks == 2 and res.failures == {}
    np.testing.assert_allclose(res.outputs["x"][:, -1, 0], x_closed_form(2.0, params["osc.k"], params["osc.c"]),
                               atol=1e-8)
    with pytest.raises(ValueError, match="chunk_size must be an integer >= 1"):
        local_ensemble(make_oscillator, (0.0, 2.0), params, chunk_size=0)
    with pytest.raises(ValueError, match="param_batches must be a non-empty dict"):
        local_ensemble(make_oscillator, (0.0, 2.0), {})
