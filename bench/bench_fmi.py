"""FMI benchmarks: model exchange against fmpy's CVode, and the co-simulation block's overhead.

Run: `.venv/bin/python bench/bench_fmi.py [--rounds N]` (needs ../shared/fmi/reference-fmus).

1. BouncingBall and VanDerPol (FMI 2.0, model exchange) over [0, 10]: our
   `ModelicaFMUME` under `simulate` (Dopri5, rtol 1e-6, atol 1e-8) beside
   `fmpy.simulate_fmu(..., solver="CVode")` at the same tolerance, timed in
   alternation; medians and the ratio ours / fmpy. Both record every step
   (fmpy: output_interval 0.01, its default grid for these FMUs is coarser).
2. Co-simulation per-step overhead: Dahlquist (FMI 2.0 CS) at dt = 1 ms over
   [0, 10] (10 000 steps) through `ModelicaFMU` under `simulate`, beside a raw
   loop of fmpy `doStep` + `getReal` calls on the same FMU; the overhead is
   (ours - raw) / steps. `fmpy.simulate_fmu` at the same step is shown too.

Timings on a shared 2-core machine are noisy: read the ratios, not the
absolute numbers.

`--against DIR [--alternations N]` compares the model-exchange rows with another
checkout of the project (e.g. `git archive <commit> | tar -x -C DIR`): each
tree's rows in a process of its own, the two alternated N times, one line per
case and run (ours / fmpy in each process, so the load cancels in the ratio).

`--corpus [--only NAME ...]` prints errors instead of timings: every Reference
FMU x interface x FMI version, our block against `fmpy.simulate_fmu` (CS: at
the communication points, dt = 0.1 over [0, 3]; ME: rtol 1e-8 against CVode at
rtol 1e-10) and against the closed form or an independent reference where one
exists (Dahlquist exp(-t), BouncingBall's bounce times, Stair's whole seconds,
StateSpace y = exp(t) u, VanDerPol our native block, Roberts SciPy Radau).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import time

import fmpy
import numpy as np

import jaxonomy as jx
from jaxonomy.fmi import ModelicaFMU, ModelicaFMUME

CORPUS = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "fmi" / "reference-fmus" / "fmi2"


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def model_exchange_rows(rounds: int) -> list[tuple]:
    rows = []
    opts = jx.SimulatorOptions(rtol=1e-6, atol=1e-8)
    for name, outputs in (("BouncingBall", ["h", "v"]), ("VanDerPol", ["x0", "x1"])):
        path = str(CORPUS / f"{name}.fmu")
        blk = ModelicaFMUME(path, name=name.lower())
        ports = {p.name: p for p in blk.output_ports}
        rec = {n: ports[n] for n in outputs}

        def ours():
            return jx.simulate(blk, blk.create_context(), (0.0, 10.0), options=opts, recorded_signals=rec)

        def theirs():
            return fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-6,
                                     stop_time=10.0, output_interval=0.01, output=outputs)

        ours()  # compile
        theirs()
        a, b = [], []
        for _ in range(rounds):
            ta, res = _timed(ours)
            tb, _ = _timed(theirs)
            a.append(ta)
            b.append(tb)
        rows.append((f"{name} ME [0,10]", statistics.median(a) * 1e3, statistics.median(b) * 1e3,
                     statistics.median(a) / statistics.median(b), len(res.time)))
    return rows


def cosim_overhead(rounds: int) -> tuple:
    path = str(CORPUS / "Dahlquist.fmu")
    dt, tf = 1e-3, 10.0
    steps = int(round(tf / dt))
    blk = ModelicaFMU(path, dt, name="dq")
    opts = jx.SimulatorOptions(max_major_steps=4 * steps)

    def ours():
        return jx.simulate(blk, blk.create_context(), (0.0, tf), options=opts)

    md = fmpy.read_model_description(path)
    unzip = fmpy.extract(path)
    from fmpy.fmi2 import FMU2Slave

    raw_fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    raw_fmu.instantiate(loggingOn=False)
    vr = [v.valueReference for v in md.modelVariables if v.name == "x"]

    def raw():
        raw_fmu.reset()
        raw_fmu.setupExperiment(startTime=0.0)
        raw_fmu.enterInitializationMode()
        raw_fmu.exitInitializationMode()
        t = 0.0
        for _ in range(steps):
            raw_fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            t += dt
            raw_fmu.getReal(vr)

    def fmpy_cs():
        return fmpy.simulate_fmu(path, fmi_type="CoSimulation", stop_time=tf, output_interval=dt, output=["x"])

    ours()
    raw()
    a, b, c = [], [], []
    for _ in range(rounds):
        a.append(_timed(ours)[0])
        b.append(_timed(raw)[0])
        c.append(_timed(fmpy_cs)[0])
    raw_fmu.terminate()
    raw_fmu.freeInstance()
    ma, mb, mc = (statistics.median(x) for x in (a, b, c))
    return ma * 1e3, mb * 1e3, mc * 1e3, (ma - mb) / steps * 1e6, steps


def _held(res, name, times):
    idx = [np.nonzero(res.time <= t + 1e-12)[0][-1] for t in times]
    return np.asarray(res.outputs[name], dtype=float)[idx]


def _held_at(time, values, t):
    """A piecewise-constant record read at times t (the last sample at or before each)."""
    idx = np.searchsorted(np.asarray(time), t, side="right") - 1
    return np.asarray(values, dtype=float)[idx]


def _pinned(blk):
    """Inputs held at their start values (what fmpy feeds an FMU given no input)."""
    for port, var in zip(blk.input_ports, blk.fmu_input_vars):
        port.fix_value(var.start if var.start is not None else np.zeros(var.shape, var.dtype))
    return blk


def corpus_table(only: set | None = None):
    """Every Reference FMU x interface x version: max error against fmpy (and the closed form)."""
    from scipy.interpolate import CubicSpline

    from jaxonomy.library import VanDerPol

    root = CORPUS.parent
    tight = jx.SimulatorOptions(rtol=1e-8, atol=1e-10)
    for version in ("fmi2", "fmi3"):
        for path in sorted((root / version).glob("*.fmu")):
            name = path.stem
            if only and name not in only:
                continue
            md = fmpy.read_model_description(str(path))
            real_out = [v.name for v in md.modelVariables if v.causality == "output"
                        and v.type not in ("String", "Binary", "Clock")]
            if md.coSimulation is not None and real_out:
                blk = _pinned(ModelicaFMU(str(path), 0.1, name="cs"))
                ports = {p.name: p for p in blk.output_ports}
                res = jx.simulate(blk, blk.create_context(), (0.0, 3.0),
                                  recorded_signals={n: ports[n] for n in real_out})
                ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=3.0, output_interval=0.1,
                                        output=real_out)
                err = max(float(np.max(np.abs(_held(res, n, ref["time"][:-1]).reshape(len(ref) - 1, -1)
                                              - np.asarray(ref[n][:-1], dtype=float).reshape(len(ref) - 1, -1))))
                          for n in real_out)
                yield (name, "CS", version, err, "-")
            if md.modelExchange is not None and real_out:
                blk = _pinned(ModelicaFMUME(str(path), name="me"))
                ports = {p.name: p for p in blk.output_ports}
                tf = 2.0 if name == "BouncingBall" else 10.0
                stiff = jx.SimulatorOptions(ode_solver_method="bdf", rtol=1e-8, atol=1e-12)
                res = jx.simulate(blk, blk.create_context(), (0.0, tf), options=stiff if name == "Roberts" else tight,
                                  recorded_signals={n: ports[n] for n in real_out})
                ref = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                                        stop_time=tf, output_interval=tf / 4000, output=real_out)
                ref = ref[np.concatenate([np.diff(ref["time"]) > 0, [True]])]  # one row per time
                closed = "-"
                if name == "Roberts":  # Robertson's stiff kinetics, against SciPy Radau at tight tolerances
                    from scipy.integrate import solve_ivp

                    def robertson(t, y):
                        return [-0.04 * y[0] + 1e4 * y[1] * y[2], 0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
                                3e7 * y[1] ** 2]

                    sol = solve_ivp(robertson, (0, tf), [1.0, 0.0, 0.0], method="Radau", rtol=1e-11, atol=1e-14,
                                    dense_output=True)
                    exact = sol.sol(np.asarray(res.time))
                    ours = max(float(np.max(np.abs(exact[i] - res.outputs[n]))) for i, n in enumerate(real_out))
                    theirs = max(float(np.max(np.abs(sol.sol(ref["time"])[i] - ref[n]))) for i, n in enumerate(real_out))
                    late = np.asarray(res.time) >= 0.1  # past the fast transient, where fmpy's grid resolves it
                    err = max(float(np.max(np.abs(CubicSpline(ref["time"], ref[n])(res.time[late])
                                                  - np.asarray(res.outputs[n])[late]))) for n in real_out)
                    yield (name, "ME", version, err, f"SciPy Radau {ours:.1e} (fmpy CVode vs Radau {theirs:.1e}); "
                                                     "bdf; vs fmpy for t >= 0.1")
                    continue
                if name == "Dahlquist":
                    closed = f"{np.max(np.abs(res.outputs['x'] - np.exp(-res.time))):.1e}"
                if name == "BouncingBall":
                    v = np.asarray(res.outputs["v"])
                    jumps = res.time[np.nonzero(np.diff(v) > 0.1)[0]]
                    t1 = np.sqrt(2 / 9.81)
                    exact = t1 + np.concatenate([[0.0], np.cumsum(2 * 0.7 ** np.arange(1, 8) * t1)])
                    exact = exact[exact < tf]
                    closed = f"bounce times {np.max(np.abs(jumps - exact)):.1e} s"
                    rj = ref["time"][np.nonzero(np.diff(ref["v"]) > 0.1)[0] + 1]  # the row at the bounce
                    yield (name, "ME", version, float(np.max(np.abs(jumps - rj))), closed + " (fmpy: bounce times)")
                    continue
                if name == "VanDerPol":
                    nat = VanDerPol(mu=1.0, x0=(2.0, 0.0), name="n")
                    rn = jx.simulate(nat, nat.create_context(), (0.0, tf), options=tight,
                                     recorded_signals={"x": nat.output_ports[0]})
                    closed = f"native block {np.max(np.abs(np.asarray(rn.outputs['x'])[:, 0] - res.outputs['x0'])):.1e}"
                if name in ("Feedthrough", "Stair", "Resource"):  # piecewise constant: both held, between events
                    if name == "Stair":
                        c = np.asarray(res.outputs["counter"])
                        closed = (f"steps at whole seconds "
                                  f"{np.max(np.abs(res.time[np.nonzero(np.diff(c))[0]] - np.arange(1, 10))):.1e} s")
                    mid = 0.5 * (ref["time"][1:] + ref["time"][:-1])
                    err = max(float(np.max(np.abs(_held_at(res.time, res.outputs[n], mid)
                                                  - _held_at(ref["time"], ref[n], mid)))) for n in real_out)
                else:  # smooth: fmpy's fine grid, cubic, at our step times
                    scale = 1.0
                    if name == "StateSpace":  # A = B = C = D = I, x0 = 0, u = (1, 2, 3): y = exp(t) u
                        exact = np.exp(res.time)[:, None] * np.array([1.0, 2.0, 3.0])
                        scale = np.abs(exact)
                        closed = f"y = exp(t) u: {np.max(np.abs(res.outputs['y'] - exact) / scale):.1e} relative"
                    err = max(float(np.max(np.abs(CubicSpline(ref["time"], ref[n])(res.time) - res.outputs[n])
                                           / scale)) for n in real_out)
                    if name == "StateSpace":
                        closed += " (vs fmpy: relative too)"
                yield (name, "ME", version, err, closed)


_ROWS_OF_TREE = ("import json, sys; sys.path[:0] = [{tree!r}, {tree!r} + '/bench']; import bench_fmi, jaxonomy; "
                 "assert jaxonomy.__file__.startswith({tree!r}); print(json.dumps(bench_fmi.model_exchange_rows({r})))")


def compare_trees(other: str, rounds: int, alternations: int) -> None:
    """The model-exchange rows of this tree and of `other`, each in its own process, alternated."""
    trees = {"this": str(pathlib.Path(__file__).resolve().parents[1]), "other": str(pathlib.Path(other).resolve())}
    print(f"other = {trees['other']}; {alternations} alternations of {rounds} rounds (medians) per tree")
    for k in range(alternations):
        for name, tree in trees.items():
            out = subprocess.run([sys.executable, "-c", _ROWS_OF_TREE.format(tree=tree, r=rounds)], cwd=tree,
                                 capture_output=True, text=True, check=True)
            for case, ours, theirs, ratio, n in json.loads(out.stdout.strip().splitlines()[-1]):
                print(f"{k} {name:5s} {case:22s} ours {ours:8.2f} ms  fmpy {theirs:8.2f} ms  ours/fmpy {ratio:5.2f}",
                      flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--corpus", action="store_true", help="print the corpus table (errors, not timings)")
    parser.add_argument("--only", nargs="*", default=None, help="with --corpus: only these FMUs (e.g. Roberts)")
    parser.add_argument("--against", help="another checkout: its model-exchange rows alternated with ours")
    parser.add_argument("--alternations", type=int, default=3)
    args = parser.parse_args()
    if args.against:
        compare_trees(args.against, args.rounds, args.alternations)
        return
    if args.corpus:
        print(f"{'FMU':14s} {'type':4s} {'ver':5s} {'max err vs fmpy':>16s}  closed form / native")
        for name, kind, version, err, closed in corpus_table(set(args.only) if args.only else None):
            print(f"{name:14s} {kind:4s} {version:5s} {err:16.1e}  {closed}", flush=True)
        return
    print(f"jaxonomy {jx.__version__}, fmpy {fmpy.__version__}, {args.rounds} rounds in alternation (medians)")
    print(f"{'case':28s} {'ours ms':>10s} {'fmpy ms':>10s} {'ours/fmpy':>10s} {'rows':>6s}")
    for name, ours, theirs, ratio, n in model_exchange_rows(args.rounds):
        print(f"{name:28s} {ours:10.2f} {theirs:10.2f} {ratio:10.2f} {n:6d}")
    ours, raw, fm, per_step, steps = cosim_overhead(args.rounds)
    print(f"\nCo-simulation, Dahlquist dt=1 ms, {steps} steps:")
    print(f"  ModelicaFMU under simulate  {ours:10.2f} ms")
    print(f"  raw fmpy doStep+getReal     {raw:10.2f} ms")
    print(f"  fmpy.simulate_fmu           {fm:10.2f} ms")
    print(f"  overhead per step (ours - raw) / steps: {per_step:.1f} us (target <= 20 us)")


if __name__ == "__main__":
    main()
