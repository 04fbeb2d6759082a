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
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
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
    _ = np


if __name__ == "__main__":
    main()
