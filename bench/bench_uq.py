"""UQ benchmark: Sobol indices of the damped oscillator's x(T), and cluster throughput.

    .venv/bin/python bench/bench_uq.py            # full run (N = 2**12, cluster sizes up to 2**16)
    .venv/bin/python bench/bench_uq.py --quick    # smaller sizes, a smoke run
    .venv/bin/python bench/bench_uq.py --no-sobol --sizes 4096,16384   # the cluster rows alone

Rows (one run, same problem, same tolerances rtol=1e-8, atol=1e-10):
1. ours: `sobol_indices(diagram, ...)`, the N (d + 2) runs fused and run by `chunked_runner` (chunks of
   1024, recorded on the grid [0, T]: the quantity is x(T)), end to end (first call, compilation
   included; then warm);
2. SALib sampling + a SciPy `solve_ivp` (RK45) loop, timed on a subset and extrapolated, + SALib analysis;
3. SALib sampling + our `simulate_batch` + SALib analysis;
4. the analysis step alone: SALib's `analyze.sobol` (100 bootstrap resamples) against our Jansen
   estimators with 100 bootstrap resamples;
5. a local two-worker Dask cluster against one process (`local_ensemble`) on growing batches, with the
   cluster's start-up time and the crossover size.
Times are wall-clock seconds; this machine is shared (2 cores, other jobs running): noisy.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jaxonomy as jx  # noqa: E402
from jaxonomy.uq import Uniform, sobol_indices  # noqa: E402
from jaxonomy.uq.batching import chunked_runner  # noqa: E402
from jaxonomy.uq.sobol import jansen_indices  # noqa: E402

T = 10.0
OPTS = jx.SimulatorOptions(rtol=1e-8, atol=1e-10)
DISTS = {"osc.k": Uniform(2.0, 6.0), "osc.c": Uniform(0.1, 0.8)}
GRID = np.array([0.0, T])
PROBLEM = {"num_vars": 2, "names": list(DISTS), "bounds": [[2.0, 6.0], [0.1, 0.8]]}


class Oscillator(jx.LeafSystem):
    def __init__(self, k=4.0, c=0.4, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_dynamic_parameter("c", c)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=_rate)
        self.declare_continuous_state_output()


def _rate(time, state, k, c):
    x, v = state.continuous_state
    return jnp.array([v, -k * x - c * v])


def build():
    builder = jx.DiagramBuilder()
    osc = builder.add(Oscillator(name="osc"))
    return builder.build(), {"x": osc.output_ports[0]}


def x_final(results):
    return results.outputs["x"][:, -1, 0]


def closed_form(k, c, t=T):
    g = c / 2
    wd = np.sqrt(k - g ** 2)
    return np.exp(-g * t) * (np.cos(wd * t) + g / wd * np.sin(wd * t))


def scipy_run(k, c):
    sol = solve_ivp(lambda t, y: [y[1], -k * y[0] - c * y[1]], (0.0, T), [1.0, 0.0], method="RK45",
                    rtol=1e-8, atol=1e-10)
    return sol.y[0, -1]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def sobol_rows(n: int, subset: int) -> list[tuple[str, float, str]]:
    from SALib.analyze import sobol as salib_sobol
    from SALib.sample import sobol as salib_sample

    diagram, rec = build()
    rows = []
    # The quantity is x(T) alone: record on the grid [0, T] instead of resampling every solver step, in
    # chunks of 1024 members (one 16k-member batch ran 4x slower per member: its working set leaves cache).
    final_only = chunked_runner(1024, time_grid=GRID)
    t_first, ours = timed(lambda: sobol_indices(diagram, (0.0, T), DISTS, x_final, n_samples=n, options=OPTS,
                                                recorded_signals=rec, key=0, batch_runner=final_only))
    cpu0 = time.process_time()
    t_warm, ours = timed(lambda: sobol_indices(diagram, (0.0, T), DISTS, x_final, n_samples=n, options=OPTS,
                                               recorded_signals=rec, key=0, batch_runner=final_only))
    cpu_warm = time.process_time() - cpu0
    runs = n * (len(DISTS) + 2)
    rows.append(("ours: sobol_indices, chunks of 1024 (first call)", t_first, f"{runs} runs"))
    rows.append(("ours: sobol_indices (warm)", t_warm, f"S1 k={ours['osc.k']['first_order']:.3f} "
                 f"c={ours['osc.c']['first_order']:.3f}"))

    x = salib_sample.sample(PROBLEM, n, calc_second_order=False, seed=1)
    cpu0 = time.process_time()
    t_sub, y_sub = timed(lambda: np.array([scipy_run(k, c) for k, c in x[:subset]]))
    cpu_scipy = (time.process_time() - cpu0) * len(x) / subset
    t_scipy = t_sub * len(x) / subset
    err_scipy = np.max(np.abs(y_sub - closed_form(x[:subset, 0], x[:subset, 1])))
    rows.append((f"SALib sample + SciPy solve_ivp loop (from {subset} runs, extrapolated)", t_scipy,
                 f"max |x(T) err| {err_scipy:.1e}"))

    batch = {"osc.k": x[:, 0], "osc.c": x[:, 1]}
    final_only(diagram, (0.0, T), batch, options=OPTS, recorded_signals=rec)  # compile this shape
    t_batch, res = timed(lambda: final_only(diagram, (0.0, T), batch, options=OPTS, recorded_signals=rec))
    y = x_final(res)
    err_ours = np.max(np.abs(y - closed_form(x[:, 0], x[:, 1])))
    t_an, si = timed(lambda: salib_sobol.analyze(PROBLEM, y, calc_second_order=False, num_resamples=100,
                                                 print_to_console=False, seed=1))
    rows.append(("SALib sample + our simulate_batch in chunks (warm) + SALib analyze", t_batch + t_an,
                 f"max |x(T) err| {err_ours:.1e}; ST k={si['ST'][0]:.3f}"))
    rows.append(("SciPy loop / ours (warm), end to end", t_scipy / t_warm, "ratio"))
    rows.append(("SciPy loop / ours (first call), end to end", t_scipy / t_first, "ratio"))
    # CPU seconds of this process: less sensitive to other jobs on a shared machine than wall time
    rows.append(("SciPy loop / ours (warm), CPU time", cpu_scipy / cpu_warm,
                 f"ratio; {cpu_scipy:.0f} s / {cpu_warm:.2f} s CPU"))

    y_abc = y.reshape(n, len(DISTS) + 2)
    y_a, y_b, y_ab = y_abc[:, 0], y_abc[:, -1], y_abc[:, 1:-1].T

    def ours_analysis():
        rows_b = np.random.default_rng(0).integers(0, n, (100, n))
        jansen_indices(y_a, y_b, y_ab)
        return jansen_indices(y_a[rows_b], y_b[rows_b], y_ab[:, rows_b].transpose(1, 0, 2))

    t_ours_an, _ = timed(ours_analysis)
    rows.append(("analysis: SALib analyze.sobol (100 resamples)", t_an, ""))
    rows.append(("analysis: ours, Jansen + 100 bootstrap resamples", t_ours_an, f"SALib/ours {t_an / t_ours_an:.1f}"))
    return rows


def cluster_rows(sizes: list[int], chunk: int) -> list[tuple[str, float, str]]:
    import cloudpickle

    from jaxonomy.uq.cluster import cluster_ensemble, local_cluster, local_ensemble

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    rows = []
    rng = np.random.default_rng(0)
    grid = np.array([0.0, T])
    t_start = time.perf_counter()
    with local_cluster(2) as client:
        started = time.perf_counter() - t_start
        rows.append(("cluster: start 2 workers", started, ""))
        warm = {"osc.k": rng.uniform(2, 6, 2 * chunk), "osc.c": rng.uniform(0.1, 0.8, 2 * chunk)}
        t_w, _ = timed(lambda: cluster_ensemble(build, (0.0, T), warm, client=client, chunk_size=chunk,
                                                options=OPTS, time_grid=grid))
        rows.append(("cluster: first tasks (import + build + compile on each worker)", t_w, ""))
        model = build()  # one process: one model, compiled once, as on each worker

        def prebuilt():
            return model

        local_ensemble(prebuilt, (0.0, T), warm, chunk_size=chunk, options=OPTS, time_grid=grid)  # compile
        for n in sizes:
            p = {"osc.k": rng.uniform(2, 6, n), "osc.c": rng.uniform(0.1, 0.8, n)}
            t_one, _ = timed(lambda: local_ensemble(prebuilt, (0.0, T), p, chunk_size=chunk, options=OPTS,
                                                    time_grid=grid))
            t_two, res = timed(lambda: cluster_ensemble(build, (0.0, T), p, client=client, chunk_size=chunk,
                                                        options=OPTS, time_grid=grid))
            assert not res.failures
            rows.append((f"cluster: N={n}: one process {t_one:.2f} s, 2 workers {t_two:.2f} s", t_one / t_two,
                         f"speed-up; {n / t_two:.0f} runs/s on the cluster"))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-cluster", action="store_true")
    ap.add_argument("--no-sobol", action="store_true")
    ap.add_argument("--sizes", type=lambda s: [int(v) for v in s.split(",")], default=None,
                    help="cluster batch sizes, e.g. 1024,4096,16384")
    args = ap.parse_args()
    n = 2 ** 9 if args.quick else 2 ** 12
    rows = [] if args.no_sobol else sobol_rows(n, 100 if args.quick else 300)
    if not args.no_cluster:
        sizes = args.sizes or ([2 ** 10, 2 ** 12] if args.quick else [2 ** 10, 2 ** 12, 2 ** 14, 2 ** 16])
        rows += cluster_rows(sizes, 512 if args.quick else 2048)
    import jax

    print(f"jaxonomy {jx.__version__}, jax {jax.__version__}; {os.cpu_count()} CPUs; "
          f"load average {os.getloadavg()[0]:.1f} (shared machine)")
    print(f"{'row':<82} {'value':>10}  note")
    for name, value, note in rows:
        print(f"{name:<82} {value:>10.3f}  {note}")


if __name__ == "__main__":
    main()
