"""`simulate_batch` with its members sharded over the local devices by `jax.sharding`.

The batched parameter and initial-state arrays are placed with a
`NamedSharding` over a one-axis `Mesh` ("members") of the devices, so the one
compiled batch program runs partitioned: each device steps its own members,
and the loop's "is any member still running" test is the only cross-device
reduction. N is padded to a multiple of the device count with copies of
member 0 (dropped from the results). On one device it is `simulate_batch`.

The UQ runners take it as `batch_runner=`; `sharded_qoi_runner` adapts it
for `sobol_indices`/`morris_screening`-style use. To try it on a CPU host:
`XLA_FLAGS=--xla_force_host_platform_device_count=4` before JAX starts.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["sharded_simulate_batch", "member_sharding"]


def member_sharding(devices: Sequence | None = None) -> NamedSharding:
    """A sharding of axis 0 (the members) over `devices` (default all local devices)."""
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("member_sharding: devices is empty; pass None for all local devices")
    return NamedSharding(Mesh(np.array(devices), ("members",)), PartitionSpec("members"))


def _pad_and_place(batches: dict, n: int, total: int, sharding: NamedSharding) -> dict:
    out = {}
    for name, values in batches.items():
        v = np.asarray(values)
        if total > n:
            v = np.concatenate([v, np.repeat(v[:1], total - n, axis=0)])
        out[name] = jax.device_put(v, sharding)
    return out


def sharded_simulate_batch(diagram, t_span, param_batches: dict | None = None, options=None,
                           recorded_signals: dict | None = None, initial_states: dict | None = None,
                           time_grid: Any = None, results_options=None, *, devices: Sequence | None = None):
    """`simulate_batch` (same arguments and results) with the members sharded over `devices`.

    Raises `ValueError` for an empty `devices` and whatever `simulate_batch` raises (a failed member's
    index is its index in the given batch: padding goes at the end)."""
    from ..simulation.batch import BatchSimulationResults, simulate_batch

    sharding = member_sharding(devices)
    n_dev = len(sharding.device_set)
    param_batches = dict(param_batches or {})
    initial_states = dict(initial_states or {})
    sizes = {int(np.shape(v)[0]) for v in {**param_batches, **initial_states}.values() if np.ndim(v) > 0}
    if n_dev == 1 or len(sizes) != 1:  # one device, or let simulate_batch report the sizes
        return simulate_batch(diagram, t_span, param_batches, options=options, recorded_signals=recorded_signals,
                              initial_states=initial_states, time_grid=time_grid, results_options=results_options)
    n = sizes.pop()
    total = -(-n // n_dev) * n_dev
    res = simulate_batch(diagram, t_span, _pad_and_place(param_batches, n, total, sharding), options=options,
                         recorded_signals=recorded_signals,
                         initial_states=_pad_and_place(initial_states, n, total, sharding),
                         time_grid=time_grid, results_options=results_options)
    if total == n:
        return res
    cut = lambda a: np.asarray(a)[:n]  # noqa: E731
    return BatchSimulationResults(time=res.time, outputs={k: v[:n] for k, v in res.outputs.items()},
                                  final_time=cut(res.final_time),
                                  final_states=jax.tree_util.tree_map(cut, res.final_states),
                                  num_samples=cut(res.num_samples), used_vmap=res.used_vmap)
