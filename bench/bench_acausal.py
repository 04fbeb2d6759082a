"""Acausal compile and simulate times: an RC ladder of N sections and a DC motor.

The ladder: N sections of series R = 1 and shunt C = 1/N, driven by a 1 V source,
simulated over [0, 5] (the issue's anchor problem). Printed beside the anchor
numbers of the existing package measured on this kind of machine (2 cores, other
jobs running). Run: `.venv/bin/python bench/bench_acausal.py [N ...]`.

`--peer PYTHON` times the same ladder on the existing package instead (package
`collimator`, its public API only), run by that interpreter of its own environment:
`.venv/bin/python bench/bench_acausal.py --peer /tmp/peer/bin/python 1 5 20`. Its
capacitors get `initial_voltage_fixed=True` (with weak initial values its initialisation
did not finish N = 5 in 9.5 minutes); the ladder's voltage at t = 5 is printed for
comparison with ours.

`--initial-state` times a warm re-simulate with a new R with and without
`block.with_consistent_initial_state` (the initial state re-solved in JAX), on the RC
ladder N = 1 (a constant initial state) and on a diode circuit whose algebraic rows
depend on R.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import numpy as np

import jaxonomy as jx
from jaxonomy.acausal import AcausalCompiler, AcausalDiagram, EqnEnv
from jaxonomy.acausal import electrical as elec
from jaxonomy.acausal import rotational as rot
from jaxonomy.framework.errors import SimulationError

# The existing package on this kind of machine (issue text): compile, first simulate, every further simulate.
ANCHOR = {1: (4.1, 10.4, 5.1), 5: (12.4, 17.3, 9.8), 20: (31.7, 15.3, 24.9)}


def rc_ladder(n: int):
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, g = elec.VoltageSource(ev, name="vs", v=1.0), elec.Ground(ev, name="g")
    ad.connect(vs, "n", g, "p")
    prev = (vs, "p")
    for k in range(1, n + 1):
        r = elec.Resistor(ev, name=f"r{k}", R=1.0)
        c = elec.Capacitor(ev, name=f"c{k}", C=1.0 / n)
        ad.connect(prev[0], prev[1], r, "p")
        ad.connect(r, "n", c, "p")
        ad.connect(c, "n", g, "p")
        prev = (r, "n")
    vm = elec.VoltageSensor(ev, name="vm")
    ad.connect(vm, "p", prev[0], prev[1])
    ad.connect(vm, "n", g, "p")
    return ev, ad


def dc_motor():
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, g = elec.VoltageSource(ev, name="vs", v=12.0), elec.Ground(ev, name="g")
    motor = elec.IdealMotor(ev, name="motor", R=1.0, K=0.1, L=1e-3, J=0.01)
    load, fix = rot.Inertia(ev, name="load", I=0.02), rot.FixedAngle(ev, name="fix")
    damper = rot.Damper(ev, name="b", D=0.001)
    speed = rot.MotionSensor(ev, name="speed", enable_flange_b=False)
    ad.connect(vs, "p", motor, "p")
    ad.connect(motor, "n", vs, "n")
    ad.connect(vs, "n", g, "p")
    ad.connect(motor, "shaft", load, "flange")
    ad.connect(motor, "housing", fix, "flange")
    ad.connect(damper, "flange_a", fix, "flange")
    ad.connect(damper, "flange_b", load, "flange")
    ad.connect(speed, "flange_a", load, "flange")
    return ev, ad


def measure(build, param: str, t_end: float = 5.0, method: str = "auto") -> dict:
    ev, ad = build()
    t0 = time.perf_counter()
    compiler = AcausalCompiler(ev, ad)
    block = compiler(name="plant")
    compile_s = time.perf_counter() - t0
    builder = jx.DiagramBuilder()
    builder.add(block)
    diagram = builder.build()
    ctx = diagram.create_context()
    opts = jx.SimulatorOptions(ode_solver_method=method)
    t0 = time.perf_counter()
    jx.simulate(diagram, ctx, (0.0, t_end), options=opts)
    first_s = time.perf_counter() - t0
    warm = []
    base = float(np.asarray(block.dynamic_parameters[param]))
    for k in range(5):
        c2 = ctx.with_parameter(f"plant.{param}", base * (1.0 + 0.01 * (k + 1)))
        t0 = time.perf_counter()
        res = jx.simulate(diagram, c2, (0.0, t_end), options=opts)
        np.asarray(res.context[block.system_id].continuous_state)
        warm.append(time.perf_counter() - t0)
    return {"compile": compile_s, "stages": dict(compiler.stage_times), "first": first_s,
            "warm": statistics.median(warm), "states": len(block.continuous_state_layout())}


# The ladder on the existing package's public API (run by its own interpreter; prints one line per N).
PEER_SCRIPT = """
import contextlib, io, sys, time, warnings
warnings.filterwarnings("ignore")
import collimator
from collimator.experimental import AcausalCompiler, AcausalDiagram, EqnEnv, electrical as elec
for n in [int(a) for a in sys.argv[1:]]:
    with contextlib.redirect_stdout(io.StringIO()):
        t0 = time.perf_counter()
        ev, ad = EqnEnv(), AcausalDiagram()
        vs, g = elec.VoltageSource(ev, name="vs", v=1.0), elec.Ground(ev, name="g")
        ad.connect(vs, "n", g, "p")
        prev = (vs, "p")
        for k in range(1, n + 1):
            r = elec.Resistor(ev, name=f"r{k}", R=1.0)
            c = elec.Capacitor(ev, name=f"c{k}", C=1.0 / n, initial_voltage=0.0, initial_voltage_fixed=True)
            ad.connect(prev[0], prev[1], r, "p"); ad.connect(r, "n", c, "p"); ad.connect(c, "n", g, "p")
            prev = (r, "n")
        vm = elec.VoltageSensor(ev, name="vm")
        ad.connect(vm, "p", prev[0], prev[1]); ad.connect(vm, "n", g, "p")
        block = AcausalCompiler(ev, ad)(name="ladder")
        compile_s = time.perf_counter() - t0
        builder = collimator.DiagramBuilder(); builder.add(block); diagram = builder.build()
        ctx = diagram.create_context()
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            res = collimator.simulate(diagram, ctx, (0.0, 5.0), recorded_signals={"v": block.output_ports[0]})
            runs.append(time.perf_counter() - t0)
    print(f"| RC ladder N={n} (existing package) | {compile_s:.2f} | {runs[0]:.2f} | {runs[1]:.2f} | "
          f"{float(res.outputs['v'][-1]):.6f} |", flush=True)
"""


def main_peer(python: str, sizes: list[int]) -> None:
    print(f"existing package via {python}; times in s (wall); noisy: shared 2-core machine")
    print("| model | compile | first simulate | second simulate | v(5) |")
    print("|---|---|---|---|---|")
    # Its log lines go to stderr; shown only when it fails.
    proc = subprocess.run([python, "-c", PEER_SCRIPT, *map(str, sizes)], stderr=subprocess.PIPE, text=True)
    if proc.returncode:
        raise SystemExit(f"the existing package's run failed ({proc.returncode}):\n{proc.stderr[-3000:]}")


def ladder_end_voltage(n: int) -> float:
    """Our ladder's sensor voltage at t = 5 (tight tolerances), to compare with the peer's."""
    ev, ad = rc_ladder(n)
    block = AcausalCompiler(ev, ad)(name="plant")
    builder = jx.DiagramBuilder()
    b = builder.add(block)
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 5.0),
                      recorded_signals={"v": b.get_output_port("vm_v")},
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    return float(np.asarray(res.outputs["v"])[-1])


def diode_circuit(R: float = 10.0):
    """2 V through R and a Shockley diode into C || RL: five algebraic rows whose initial values depend on R."""
    ev, ad = EqnEnv(), AcausalDiagram()
    vs, rs = elec.VoltageSource(ev, name="vs", v=2.0), elec.Resistor(ev, name="rs", R=R)
    d = elec.Diode(ev, name="d", Ids=1e-6, Rp=1e8, Vt=0.04)
    c = elec.Capacitor(ev, name="c", C=1e-5, initial_voltage=0.0, initial_voltage_fixed=True)
    rl, g, cs = elec.Resistor(ev, name="rl", R=1000.0), elec.Ground(ev, name="g"), elec.CurrentSensor(ev, name="cs")
    for a, b in [((vs, "p"), (rs, "p")), ((rs, "n"), (cs, "p")), ((cs, "n"), (d, "p")), ((d, "n"), (c, "p")),
                 ((c, "p"), (rl, "p")), ((c, "n"), (rl, "n")), ((rl, "n"), (vs, "n")), ((vs, "n"), (g, "p"))]:
        ad.connect(a[0], a[1], b[0], b[1])
    return ev, ad


def measure_initial_state(build, param: str, base: float, t_end: float, method: str, runs: int = 7) -> tuple:
    """Median warm simulate with a new `param` (ms): from the context's state as it is, then with
    `block.with_consistent_initial_state` (the JAX re-solve) included; None where the former fails."""
    ev, ad = build()
    block = AcausalCompiler(ev, ad)(name="plant")
    builder = jx.DiagramBuilder()
    builder.add(block)
    diagram = builder.build()
    ctx = diagram.create_context()
    opts = jx.SimulatorOptions(ode_solver_method=method)
    jx.simulate(diagram, ctx, (0.0, t_end), options=opts)
    block.with_consistent_initial_state(ctx)  # the solver's one compile
    plain, resolved = [], []
    for k in range(runs):
        c2 = ctx.with_parameter(f"plant.{param}", base * (1.0 + 0.01 * (k + 1)))
        for out, c in ((plain, None), (resolved, c2)):
            t0 = time.perf_counter()
            try:
                res = jx.simulate(diagram, c2 if c is None else block.with_consistent_initial_state(c),
                                  (0.0, t_end), options=opts)
                np.asarray(res.context[block.system_id].continuous_state)
                out.append(time.perf_counter() - t0)
            except SimulationError:
                out.append(float("nan"))
    med = [statistics.median(v) * 1e3 if not any(np.isnan(v)) else None for v in (plain, resolved)]
    return med[0], med[1], block._model.initial_solver.depends_on_parameters


def main_initial_state() -> None:
    print("| model | initial state depends on R | warm re-simulate, state as it is | with the JAX re-solve |")
    print("|---|---|---|---|")
    for label, build, param, base, t_end, method in [
            ("RC ladder N=1", lambda: rc_ladder(1), "r1_R", 1.0, 5.0, "auto"),
            ("diode circuit (BDF)", diode_circuit, "rs_R", 10.0, 2e-3, "bdf")]:
        plain, resolved, depends = measure_initial_state(build, param, base, t_end, method)
        plain_s = f"{plain:.2f} ms" if plain is not None else "fails at t0"
        print(f"| {label} | {'yes' if depends else 'no'} | {plain_s} | {resolved:.2f} ms |", flush=True)


def main(argv: list[str]) -> None:
    if argv and argv[0] == "--initial-state":
        main_initial_state()
        return
    if argv and argv[0] == "--peer":
        if len(argv) < 2:
            raise SystemExit("bench_acausal.py --peer PYTHON [N ...]: give the existing package's interpreter")
        sizes = [int(a) for a in argv[2:]] or [1, 5, 20]
        main_peer(argv[1], sizes)
        print("ours, v(5): " + ", ".join(f"N={n}: {ladder_end_voltage(n):.6f}" for n in sizes))
        return
    sizes = [int(a) for a in argv] or [1, 5, 20, 50]
    print(f"jaxonomy {jx.__version__}; times in s (wall); noisy: shared 2-core machine")
    print("| model | states | compile | (processing / pantelides / dummy / BLT / codegen / init / block) | "
          "first simulate | warm re-simulate (new R) | anchor compile / first / further |")
    print("|---|---|---|---|---|---|---|")
    rows = [(f"RC ladder N={n}", (lambda n=n: rc_ladder(n)), "r1_R", ANCHOR.get(n)) for n in sizes]
    rows.append(("DC motor + load", dc_motor, "motor_R", None))
    for label, build, param, anchor in rows:
        m = measure(build, param)
        st = m["stages"]
        stages = " / ".join(f"{st.get(k, 0.0):.3f}" for k in ("diagram_processing", "pantelides",
                                                                 "dummy_derivatives", "blt", "codegen",
                                                                 "initialization", "leaf_system"))
        anc = " / ".join(f"{a:.1f}" for a in anchor) if anchor else "-"
        ratio = f" ({m['compile'] / anchor[0]:.2f}x)" if anchor else ""
        print(f"| {label} | {m['states']} | {m['compile']:.2f}{ratio} | {stages} | {m['first']:.2f} | "
              f"{1e3 * m['warm']:.1f} ms | {anc} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
