"""Library benchmark: a 20-block diagram against the same model as one hand-fused LeafSystem.

The model: a reference (Sine + Step) tracked by a PID whose output goes
through a Saturate and a LookupTable1d actuator map into a plant with
quadratic drag and a cosine disturbance (two Integrators), plus the
integrated absolute error. Blocks (20): Sine, Step, Clock, 2 x Adder for the
reference and the error, PID, Saturate, LookupTable1d, 4 x Gain,
Trigonometric, Adder (force), 2 x Abs, Product, 3 x Integrator.

The fused model computes the same equations in one ODE and declares the same
events (the step time and the two saturation limits).

Run: `.venv/bin/python bench/bench_library.py` (`--quick` for fewer repeats).
Prints compile time, simulate time per simulated second, and their ratios.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxonomy as jx  # noqa: E402
from jaxonomy.library import (  # noqa: E402
    Abs,
    Adder,
    Clock,
    Gain,
    Integrator,
    LookupTable1d,
    PID,
    Product,
    Saturate,
    Sine,
    Step,
    Trigonometric,
)

T_END = 10.0
KP, KI, KD, N = 4.0, 1.0, 2.0, 50.0
U_MAX = 3.0
MAP_X = np.linspace(-3.0, 3.0, 7)
MAP_Y = np.tanh(MAP_X / 2.0) * 3.0
ACT_GAIN, DIST_GAIN, DRAG = 0.8, 0.2, 0.05


def library_diagram():
    b = jx.DiagramBuilder()
    sine = b.add(Sine(amplitude=1.0, frequency=0.5, name="sine"))
    step = b.add(Step(start_value=0.0, end_value=0.5, step_time=1.0, name="step"))
    ref = b.add(Adder(2, name="ref"))
    err = b.add(Adder(2, operators="+-", name="err"))
    pid = b.add(PID(kp=KP, ki=KI, kd=KD, n=N, name="pid"))
    sat = b.add(Saturate(upper_limit=U_MAX, lower_limit=-U_MAX, name="sat"))
    act_map = b.add(LookupTable1d(MAP_X, MAP_Y, "linear", name="map"))
    act = b.add(Gain(ACT_GAIN, name="act"))
    clock = b.add(Clock(name="clock"))
    cos = b.add(Trigonometric("cos", name="cos"))
    dist = b.add(Gain(DIST_GAIN, name="dist"))
    force = b.add(Adder(3, operators="++-", name="force"))
    vel = b.add(Integrator(0.0, name="vel"))
    vabs = b.add(Abs(name="vabs"))
    vv = b.add(Product(2, name="vv"))
    drag = b.add(Gain(DRAG, name="drag"))
    pos = b.add(Integrator(0.0, name="pos"))
    sensor = b.add(Gain(1.0, name="sensor"))
    eabs = b.add(Abs(name="eabs"))
    iae = b.add(Integrator(0.0, name="iae"))
    c = b.connect
    c(sine.output_ports[0], ref.input_ports[0])
    c(step.output_ports[0], ref.input_ports[1])
    c(ref.output_ports[0], err.input_ports[0])
    c(sensor.output_ports[0], err.input_ports[1])
    c(err.output_ports[0], pid.input_ports[0])
    c(pid.output_ports[0], sat.input_ports[0])
    c(sat.output_ports[0], act_map.input_ports[0])
    c(act_map.output_ports[0], act.input_ports[0])
    c(clock.output_ports[0], cos.input_ports[0])
    c(cos.output_ports[0], dist.input_ports[0])
    c(act.output_ports[0], force.input_ports[0])
    c(dist.output_ports[0], force.input_ports[1])
    c(drag.output_ports[0], force.input_ports[2])
    c(force.output_ports[0], vel.input_ports[0])
    c(vel.output_ports[0], vabs.input_ports[0])
    c(vel.output_ports[0], vv.input_ports[0])
    c(vabs.output_ports[0], vv.input_ports[1])
    c(vv.output_ports[0], drag.input_ports[0])
    c(vel.output_ports[0], pos.input_ports[0])
    c(pos.output_ports[0], sensor.input_ports[0])
    c(err.output_ports[0], eabs.input_ports[0])
    c(eabs.output_ports[0], iae.input_ports[0])
    diagram = b.build()
    assert len(diagram.nodes) == 20
    return diagram, {"y": sensor.output_ports[0]}, ("pid", "vel", "pos", "iae")


class Fused(jx.LeafSystem):
    """The same model written by hand: state [pid (2), v, p, iae]."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.zeros(5), ode=self._ode)
        self.declare_output_port(lambda t, s, **p: s.continuous_state[3], name="y", requires_inputs=False)
        # The library's events: the step edge (a one-shot tick, as Step does) and the two saturation limits.
        self.declare_discrete_state(default_value=False)
        self.declare_periodic_update(lambda t, s, **p: jnp.asarray(True), period=float("inf"), offset=1.0)
        self.declare_zero_crossing(lambda t, s, **p: self._pid_out(s, t) - U_MAX, name="upper")
        self.declare_zero_crossing(lambda t, s, **p: self._pid_out(s, t) + U_MAX, name="lower")

    @staticmethod
    def _error(t, s):
        ref = jnp.sin(0.5 * t) + jnp.where(s.discrete_state, 0.5, 0.0)
        return ref - s.continuous_state[3]

    def _pid_out(self, s, t=None):
        C = jnp.array([KI * N, KP * N + KI - (KP + KD * N) * N])
        return C @ s.continuous_state[:2] + (KP + KD * N) * self._error(t, s)

    def _ode(self, time, state, **params):
        x = state.continuous_state
        e = self._error(time, state)
        u = jnp.clip(self._pid_out(state, time), -U_MAX, U_MAX)
        a = ACT_GAIN * jnp.interp(u, MAP_X, MAP_Y) + DIST_GAIN * jnp.cos(time) - DRAG * x[2] * jnp.abs(x[2])
        pid_dot = jnp.stack([x[1], -N * x[1] + e])
        return jnp.concatenate([pid_dot, jnp.stack([a, x[2], jnp.abs(e)])])


def measure(system, signals, repeats, options=None):
    """(compile seconds, median run seconds, result) of simulate over [0, T_END]."""
    ctx = system.create_context()
    t = time.perf_counter()
    res = jx.simulate(system, ctx, (0.0, T_END), recorded_signals=signals, options=options)
    first = time.perf_counter() - t
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = jx.simulate(system, ctx, (0.0, T_END), recorded_signals=signals, options=options)
        runs.append(time.perf_counter() - t)
    run = statistics.median(runs)
    return first - run, run, res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats instead of 15")
    args = parser.parse_args()
    repeats = 3 if args.quick else 15

    diagram, lib_signals, state_blocks = library_diagram()
    fused = Fused(name="fused")
    lib_compile, lib_run, lib_res = measure(diagram, lib_signals, repeats)
    fused_compile, fused_run, fused_res = measure(fused, {"y": fused.output_ports[0]}, repeats)

    x_lib = np.concatenate([np.ravel(lib_res.context[diagram[n].system_id].continuous_state) for n in state_blocks])
    x_fused = np.asarray(fused_res.context.continuous_state)
    agree = float(np.max(np.abs(x_lib - x_fused)))

    print(f"jaxonomy library benchmark: {platform.processor() or platform.machine()}, "
          f"jax {jax.__version__}, {jax.devices()[0].platform}; {repeats} repeats, t_span = (0, {T_END:g}) s")
    print("model: 20-block diagram (Sine, Step, Clock, Adder x3, PID, Saturate, LookupTable1d, Gain x4, "
          "Trigonometric, Abs x2, Product, Integrator x3) vs one hand-fused LeafSystem")
    print()
    print(f"{'':34}{'library (20 blocks)':>22}{'hand-fused':>14}{'ratio':>10}")
    print(f"{'compile time [s]':34}{lib_compile:22.3f}{fused_compile:14.3f}{lib_compile / fused_compile:10.2f}")
    print(f"{'simulate time per simulated s [ms]':34}{lib_run / T_END * 1e3:22.3f}{fused_run / T_END * 1e3:14.3f}"
          f"{lib_run / fused_run:10.2f}")
    print(f"{'accepted / rejected solver steps':34}"
          f"{f'{lib_res.stats.accepted_steps} / {lib_res.stats.rejected_steps}':>22}"
          f"{f'{fused_res.stats.accepted_steps} / {fused_res.stats.rejected_steps}':>14}")
    print(f"{'events':34}{lib_res.stats.events:22d}{fused_res.stats.events:14d}")
    print(f"{'recorded samples':34}{len(lib_res.time):22d}{len(fused_res.time):14d}")
    print()
    print(f"final states agree to {agree:.2e} (max abs difference)")


if __name__ == "__main__":
    main()
