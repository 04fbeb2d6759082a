"""Closed-loop linear MPC: the native JAX QP solver vs the OSQP backend.

Plant: a cart-pole linearised about upright (4 states, 1 input). MPC: horizon
20, dt = 0.05, |u| <= 4 (active during the first swing), 10 s of closed loop
(200 QP solves inside one simulation). Both backends solve the same condensed
QP; the script checks that the closed loops agree to 1e-4 and prints the
post-compile median wall time of a whole simulation, the time per QP solve
and the ratio. OSQP runs through `jax.pure_callback` with eps 1e-7 and
polishing (its defaults, 1e-3, would not agree to 1e-4).

Run: `.venv/bin/python bench/bench_mpc.py [--quick]`.

OpenBLAS is pinned to one thread (unless set): on a small, busy machine its
threads fight over the cores and every small LAPACK call in the native solver
gets 10-60x slower.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxonomy as jx  # noqa: E402
from jaxonomy.library import LinearDiscreteTimeMPC, LTISystem  # noqa: E402
from jaxonomy.optimization import solve_qp  # noqa: E402

# Cart-pole about upright: x = [cart position, cart velocity, pole angle, pole rate], u = force.
M_CART, M_POLE, L_POLE, G = 1.0, 0.2, 0.5, 9.81
A = np.array([
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, -M_POLE * G / M_CART, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [0.0, 0.0, (M_CART + M_POLE) * G / (M_CART * L_POLE), 0.0],
])
B = np.array([[0.0], [1.0 / M_CART], [0.0], [-1.0 / (M_CART * L_POLE)]])
X0 = [0.5, 0.0, 0.2, 0.0]
N, DT, T_END, U_MAX = 20, 0.05, 10.0, 4.0


def build(backend: str, warm_start: bool = False):
    b = jx.DiagramBuilder()
    plant = b.add(LTISystem(A, B, np.eye(4), np.zeros((4, 1)), initialize_states=X0, name="plant"))
    mpc = b.add(LinearDiscreteTimeMPC(plant, Q=[10.0, 1.0, 10.0, 1.0], R=[0.1], N=N, dt=DT, lbu=-U_MAX, ubu=U_MAX,
                                      backend=backend, warm_start=warm_start, name="mpc"))
    b.connect(plant.output_ports[0], mpc.input_ports[0])
    b.connect(mpc.output_ports[0], plant.input_ports[0])
    diagram = b.build()
    signals = {"x": plant.output_ports[0], "u": mpc.output_ports[0]}
    return diagram, mpc, signals


def timed_runs(diagram, signals, repeats: int):
    ctx = diagram.create_context()
    t0 = time.perf_counter()
    res = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=signals)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=signals)
        times.append(time.perf_counter() - t0)
    return res, first, statistics.median(times)


def per_solve(mpc, repeats: int):
    """Median time of one QP solve at the initial state: native (jitted) and OSQP (setup + solve)."""
    from jaxonomy.library.mpc import _osqp_solve_host

    params = mpc.dynamic_parameters
    x0 = jnp.asarray(X0)
    P, q, G, h, lb, ub = jax.jit(mpc.qp_matrices)(x0, params)
    native = jax.jit(lambda P, q: solve_qp(P, q, lb=lb, ub=ub).x)
    native(P, q).block_until_ready()
    t_native = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        native(P, q).block_until_ready()
        t_native.append(time.perf_counter() - t0)
    host = _osqp_solve_host(mpc._osqp_settings)
    Pn, qn, C = np.asarray(P), np.asarray(q), np.eye(q.size)
    t_osqp = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        x_osqp, _ = host(Pn, qn, C, np.asarray(lb), np.asarray(ub), np.full(q.size, np.nan))
        t_osqp.append(time.perf_counter() - t0)
    diff = float(np.abs(np.asarray(native(P, q)) - x_osqp).max())
    return statistics.median(t_native), statistics.median(t_osqp), diff


def main() -> int:
    quick = "--quick" in sys.argv
    repeats = 3 if quick else 7
    rows = []
    results = {}
    for label, backend, warm in (("native", "native", False), ("native, warm start", "native", True),
                                 ("osqp", "osqp", False)):
        diagram, mpc, signals = build(backend, warm)
        res, first, median = timed_runs(diagram, signals, repeats)
        results[label] = res
        rows.append((label, first, median))
    ref = results["osqp"]
    n_solves = int(round(T_END / DT))
    print(f"Closed-loop linear MPC: 4 states, 1 input, N={N}, dt={DT}, |u|<={U_MAX}, {T_END:g} s "
          f"({n_solves} QP solves)")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"jax {jax.__version__}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print()
    print("| backend | first run (compile + run) s | median run s | per solve ms | vs osqp | max abs du vs osqp |")
    print("|---|---|---|---|---|---|")
    t_osqp_run = rows[-1][2]
    ok = True
    for label, first, median in rows:
        du = float(np.abs(results[label].outputs["u"] - ref.outputs["u"]).max())
        ok &= du <= 1e-4
        print(f"| {label} | {first:.2f} | {median:.3f} | {1e3 * median / n_solves:.3f} | "
              f"{median / t_osqp_run:.2f}x | {du:.1e} |")
    _, mpc, _ = build("native")
    t_nat, t_osqp, dx = per_solve(mpc, 50 if not quick else 10)
    print()
    print(f"one QP alone (n={N}, box only): native {1e3 * t_nat:.3f} ms, OSQP setup+solve {1e3 * t_osqp:.3f} ms "
          f"(ratio native/osqp {t_nat / t_osqp:.2f}), max |dx| {dx:.1e}")
    u_max = float(np.abs(ref.outputs["u"]).max())
    print(f"input limit active: max |u| = {u_max:.4f}; final state {np.round(ref.outputs['x'][-1], 5)}")
    print("same answers to 1e-4:", "yes" if ok else "NO")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
