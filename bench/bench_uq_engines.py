"""Why jaxonomy.uq.cluster uses Dask: start-up, first task and task throughput of a two-worker local Dask and
Ray cluster, in the same run on the same machine (docs/uq.md has the table).

Ray is not a dependency of jaxonomy; run this in an environment with both engines:

    python -m venv /tmp/engines && /tmp/engines/bin/pip install ray "dask[distributed]" numpy
    /tmp/engines/bin/python bench/bench_uq_engines.py

The "chunk" tasks (about 50 ms of NumPy work each) stand in for a compiled simulate_batch chunk; the
small tasks measure the engine's per-task overhead.
"""
import os, sys, time
import numpy as np

def small(i):
    return float(np.sum(np.arange(1000.0) * i))

def chunk(i):
    # about 50 ms of NumPy work: a stand-in for one compiled simulate_batch chunk
    a = np.random.default_rng(i).standard_normal((200, 200))
    for _ in range(20):
        a = np.tanh(a @ a / 200.0)
    return float(a.sum())

def dask_rows():
    from distributed import Client, LocalCluster
    t = time.perf_counter()
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    start = time.perf_counter() - t
    t = time.perf_counter(); client.submit(small, 1).result(); first = time.perf_counter() - t
    t = time.perf_counter(); client.gather(client.map(small, range(500))); rate = 500 / (time.perf_counter() - t)
    t = time.perf_counter(); client.gather(client.map(chunk, range(40))); big = time.perf_counter() - t
    client.close(); cluster.close()
    return start, first, rate, big

def ray_rows():
    import ray
    t = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    rsmall, rchunk = ray.remote(small), ray.remote(chunk)
    start = time.perf_counter() - t
    t = time.perf_counter(); ray.get(rsmall.remote(1)); first = time.perf_counter() - t
    t = time.perf_counter(); ray.get([rsmall.remote(i) for i in range(500)]); rate = 500 / (time.perf_counter() - t)
    t = time.perf_counter(); ray.get([rchunk.remote(i) for i in range(40)]); big = time.perf_counter() - t
    ray.shutdown()
    return start, first, rate, big

if __name__ == "__main__":
    t = time.perf_counter(); [chunk(i) for i in range(40)]; serial = time.perf_counter() - t
    import ray, distributed
    print(f"ray {ray.__version__}, distributed {distributed.__version__}; load average {os.getloadavg()[0]:.1f}")
    print(f"serial: 40 chunks {serial:.2f} s")
    for name, fn in (("dask", dask_rows), ("ray", ray_rows)):
        s, f, r, b = fn()
        print(f"{name}: start 2 workers {s:.2f} s, first task {f:.3f} s, {r:.0f} small tasks/s, "
              f"40 chunks {b:.2f} s (x{serial / b:.2f} vs serial)")
