"""Member sharding over 4 forced host devices, in a subprocess (XLA_FLAGS is read when JAX starts)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from jaxonomy.uq.sharding import member_sharding, sharded_simulate_batch

from .oscillator import TIGHT, make_oscillator


def test_sharded_runs_equal_the_single_device_run():
    script = os.path.join(os.path.dirname(__file__), "sharded_check.py")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, script], capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0 and "SHARDED OK" in out.stdout, out.stderr[-3000:]


def test_one_device_is_simulate_batch():
    import jaxonomy as jx

    diagram, rec = make_oscillator()
    p = {"osc.k": np.array([3.0, 4.0]), "osc.c": np.array([0.3, 0.4])}
    a = jx.simulate_batch(diagram, (0.0, 1.0), p, options=TIGHT, recorded_signals=rec)
    b = sharded_simulate_batch(diagram, (0.0, 1.0), p, options=TIGHT, recorded_signals=rec)
    np.testing.assert_array_equal(a.outputs["x"], b.outputs["x"])
    with pytest.raises(ValueError, match="member_sharding: devices is empty"):
        member_sharding([])
