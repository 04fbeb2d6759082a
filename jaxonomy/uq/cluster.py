"""Ensembles past one machine: members chunked into tasks on a Dask distributed cluster.

Needs the `dask` extra (`pip install 'jaxonomy[dask]'`, i.e. dask[distributed]).

A diagram does not travel between processes (its ports hold live references);
each worker instead calls `model_factory() -> (diagram, recorded_signals)`
once, on its first task, and keeps the result in a worker plugin for the
cluster's lifetime (later calls with the same factory reuse it, compiled). Every task is one `simulate_batch` of `chunk_size`
members (the last chunk padded to that size), so each worker compiles once.
A chunk with failing members is rerun member by member on its worker, and
those members are reported by index; a task that raises (a worker lost, an
exception) is retried `max_retries` times by Dask, then its members are
reported as failed with the error. Results come back as soon as tasks finish.

Point it at a real cluster with `Client("tcp://scheduler:8786")`: the
workers need jaxonomy and the module of `model_factory` importable (or the
module registered with `cloudpickle.register_pickle_by_value`).

Why Dask and not Ray (measured on this 2-core machine, shared, docs/uq.md):
a local two-worker cluster starts in about 10 s against Ray's 18 s, the
first tasks return in 0.2 s against 1.9 s, a remote cluster is one address,
and task retries and per-task errors are built in. Ray dispatches small tasks
faster (880/s against 50/s) but a task here is a whole compiled batch.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time as _time
from typing import Any, Callable, Iterator

import numpy as np

from ._evaluate import sample_size
from .propagation import _run_chunk

__all__ = ["EnsembleResult", "cluster_ensemble", "local_ensemble", "local_cluster", "require_distributed"]

_PLUGIN = "jaxonomy-uq-model"


def require_distributed():
    """The `distributed` module, or an ImportError saying which extra to install."""
    try:
        import distributed
    except ImportError as error:
        raise ImportError("jaxonomy.uq.cluster needs Dask distributed: pip install 'jaxonomy[dask]' "
                          "(or pip install 'dask[distributed]')") from error
    return distributed


@dataclasses.dataclass(frozen=True)
class EnsembleResult:
    """`outputs[s]` (N, T, ...) on the grid `time`, NaN rows for failed members; `failures` maps member
    index -> reason; `n_tasks` chunks ran; `workers` the worker that ran each task; `wall_s` the time."""

    time: np.ndarray
    outputs: dict
    failures: dict
    n_tasks: int
    workers: tuple
    wall_s: float


def _chunks(param_batches: dict, chunk_size: int) -> Iterator[tuple[int, int, dict]]:
    n = sample_size(param_batches, "ensemble")
    size = min(chunk_size, n)
    for start in range(0, n, size):
        stop = min(start + size, n)
        chunk = {k: np.asarray(v)[start:stop] for k, v in param_batches.items()}
        if stop - start < size:
            chunk = {k: np.concatenate([v, np.repeat(v[:1], size - (stop - start), axis=0)])
                     for k, v in chunk.items()}
        yield start, stop, chunk


def _simulate_chunk(model, t_span, chunk, options, grid, m):
    from ..simulation.batch import simulate_batch

    diagram, recorded = model
    outputs, fails = _run_chunk(diagram, t_span, chunk, options, recorded, grid, simulate_batch)
    return {k: np.asarray(v)[:m] for k, v in outputs.items()}, {i: r for i, r in fails.items() if i < m}


def _model_plugin(factory: Callable):
    """(name, a WorkerPlugin holding one worker's model, built on the worker's first task). The name is a
    hash of the pickled factory, so later calls with the same factory reuse the built, compiled model."""
    import hashlib

    import cloudpickle
    from distributed.diagnostics.plugin import WorkerPlugin

    name = f"{_PLUGIN}-{hashlib.sha1(cloudpickle.dumps(factory)).hexdigest()[:16]}"

    class ModelPlugin(WorkerPlugin):
        idempotent = True  # registering the same name again keeps the workers' built models

        def __init__(self, factory):
            self.factory = factory
            self.model = None

        def setup(self, worker=None):
            self.model = None

    return name, ModelPlugin(factory)


def _worker_task(plugin_name, t_span, chunk, options, grid, m):
    import distributed

    worker = distributed.get_worker()
    plugin = worker.plugins[plugin_name]
    if plugin.model is None:
        plugin.model = plugin.factory()
    outputs, fails = _simulate_chunk(plugin.model, t_span, chunk, options, grid, m)
    return outputs, fails, worker.address


def _assemble(n, grid, parts, failures, n_tasks, workers, t0) -> EnsembleResult:
    outputs: dict[str, np.ndarray] = {}
    for start, stop, outs in parts:
        for name, values in outs.items():
            if name not in outputs:
                outputs[name] = np.full((n,) + values.shape[1:], np.nan)
            outputs[name][start:stop] = values
    return EnsembleResult(time=grid, outputs=outputs, failures=dict(sorted(failures.items())), n_tasks=n_tasks,
                          workers=tuple(workers), wall_s=_time.perf_counter() - t0)


def _check(param_batches, chunk_size, t_span, time_grid, who):
    if not isinstance(param_batches, dict) or not param_batches:
        raise ValueError(f"{who}: param_batches must be a non-empty dict {{param_path: (N,) array}}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"{who}: chunk_size must be an integer >= 1, got {chunk_size!r}")
    t0, tf = (float(t) for t in t_span)
    return np.linspace(t0, tf, 201) if time_grid is None else np.asarray(time_grid, dtype=float)


def local_ensemble(model_factory: Callable, t_span, param_batches: dict, *, chunk_size: int = 1024, options=None,
                   time_grid: Any = None) -> EnsembleResult:
    """The same chunked run in this process (the single-process reference of `cluster_ensemble`)."""
    grid = _check(param_batches, chunk_size, t_span, time_grid, "local_ensemble")
    t0 = _time.perf_counter()
    model = model_factory()
    n = sample_size(param_batches, "local_ensemble")
    parts, failures, n_tasks = [], {}, 0
    for start, stop, chunk in _chunks(param_batches, chunk_size):
        outs, fails = _simulate_chunk(model, t_span, chunk, options, grid, stop - start)
        parts.append((start, stop, outs))
        failures.update({start + i: r for i, r in fails.items()})
        n_tasks += 1
    return _assemble(n, grid, parts, failures, n_tasks, ["local"] * n_tasks, t0)


def cluster_ensemble(model_factory: Callable, t_span, param_batches: dict, *, client: Any = None,
                     chunk_size: int = 1024, options=None, time_grid: Any = None, max_retries: int = 1,
                     timeout: float | None = None) -> EnsembleResult:
    """Run the members of `param_batches` as `simulate_batch` chunks on the workers of `client`
    (a `distributed.Client`; default: the current one).

    `model_factory` must be picklable (a module-level function). Returns an `EnsembleResult` with the
    outputs in member order; a member whose run failed, or whose task failed after `max_retries`
    retries, is in `failures` with the reason (its rows are NaN), never dropped. `timeout` (s) bounds
    the wait for all tasks; tasks not done by then are cancelled and reported as failures."""
    distributed = require_distributed()
    who = "cluster_ensemble"
    grid = _check(param_batches, chunk_size, t_span, time_grid, who)
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise ValueError(f"{who}: max_retries must be an integer >= 0, got {max_retries!r}")
    client = client or distributed.get_client()
    t0 = _time.perf_counter()
    n = sample_size(param_batches, who)
    plugin_name, plugin = _model_plugin(model_factory)
    client.register_plugin(plugin, name=plugin_name)
    futures, spans = [], {}
    for start, stop, chunk in _chunks(param_batches, chunk_size):
        fut = client.submit(_worker_task, plugin_name, t_span, chunk, options, grid, stop - start, retries=max_retries,
                            pure=False)
        futures.append(fut)
        spans[fut.key] = (start, stop)
    parts, failures, workers = [], {}, []
    try:
        for fut in distributed.as_completed(futures, timeout=timeout):
            start, stop = spans[fut.key]
            if fut.status == "finished":
                outs, fails, address = fut.result()
                parts.append((start, stop, outs))
                failures.update({start + i: r for i, r in fails.items()})
                workers.append(address)
            else:
                reason = f"task failed after {max_retries} retries: {fut.exception()!r}"
                failures.update({i: reason for i in range(start, stop)})
    except distributed.TimeoutError:
        done = {start for start, _, _ in parts} | {i for i in failures}
        for fut in futures:
            start, stop = spans[fut.key]
            if start not in done:
                fut.cancel()
                failures.update({i: f"not done within timeout={timeout} s" for i in range(start, stop)})
    return _assemble(n, grid, sorted(parts, key=lambda p: p[0]), failures, len(futures), workers, t0)


@contextlib.contextmanager
def local_cluster(n_workers: int = 2, *, timeout: float = 120.0, **kwargs: Any):
    """A `distributed.Client` on a local cluster of `n_workers` single-threaded processes, closed on exit
    (for tests, benchmarks and trying things; a real cluster is `distributed.Client(address)`).

    The workers run without Dask's statistical profiler (`distributed.worker.profile.enabled`), which
    samples every thread's stack every 10 ms: on the batch tasks here it cost the workers 23-25% more CPU
    per member (bench/README.md). Set the same for the workers of a real cluster (docs/uq.md)."""
    import dask

    distributed = require_distributed()
    with dask.config.set({"distributed.worker.profile.enabled": False}):  # the workers take the config
        cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, death_timeout=timeout, **kwargs)
    client = distributed.Client(cluster, timeout=timeout)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
