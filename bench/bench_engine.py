"""Engine benchmarks: jaxonomy beside diffrax and SciPy on the same problems, in one run.

Run: `.venv/bin/python bench/bench_engine.py` (add `--quick` for fewer repeats).
Prints one table of post-compile medians and ratios; bench/README.md records it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import jax

jax.config.update("jax_enable_x64", True)

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import jaxonomy as jx  # noqa: E402
from timing import median_time, median_times, median_times_blocked  # noqa: E402

ROWS: list[tuple[str, str]] = []


def row(name: str, value: str) -> None:
    ROWS.append((name, value))
    print(f"{name:<62} {value}", flush=True)


# -- systems -------------------------------------------------------------------------
class VanDerPol(jx.LeafSystem):
    def __init__(self, mu=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mu", mu)
        self.declare_continuous_state(default_value=jnp.array([2.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, mu):
        x, v = state.continuous_state
        return jnp.array([v, mu * (1 - x * x) * v - x])


class Robertson(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0, 0.0]), ode=self._ode)

    def _ode(self, time, state):
        return rober(time, state.continuous_state)


def rober(t, y):
    y1, y2, y3 = y[0], y[1], y[2]
    return jnp.array([-0.04 * y1 + 1e4 * y2 * y3, 0.04 * y1 - 1e4 * y2 * y3 - 3e7 * y2**2, 3e7 * y2**2])


def rober_np(t, y):
    """The same right-hand side in plain NumPy, for SciPy (a JAX one would be slow there)."""
    y1, y2, y3 = y
    return [-0.04 * y1 + 1e4 * y2 * y3, 0.04 * y1 - 1e4 * y2 * y3 - 3e7 * y2**2, 3e7 * y2**2]


class Ball(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("g", 9.81)
        self.declare_dynamic_parameter("e", 0.85)
        self.declare_continuous_state(default_value=jnp.array([5.0, 0.0]),
                                      ode=lambda t, s, g, e: jnp.array([s.continuous_state[1], -g]))
        self.declare_continuous_state_output()
        self.declare_zero_crossing(lambda t, s, g, e: s.continuous_state[0],
                                   lambda t, s, g, e: s.with_continuous_state(
                                       jnp.array([0.0, -e * s.continuous_state[1]])),
                                   direction="positive_then_non_positive")


class SpringMass(jx.LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("mass", 1.0)
        self.declare_dynamic_parameter("k", 10.0)
        self.declare_dynamic_parameter("c", 0.1)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, mass, k, c):
        x, v = state.continuous_state
        return jnp.array([v, -(k * x + c * v) / mass])


def diffrax_solve(f, y0, t1, solver, rtol, atol, args=None, max_steps=100000, adjoint=None, saveat=None):
    term = diffrax.ODETerm(lambda t, y, a: f(t, y, a))
    kwargs = {}
    if adjoint is not None:
        kwargs["adjoint"] = adjoint
    return diffrax.diffeqsolve(term, solver, 0.0, t1, None, y0, args=args,
                               stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
                               max_steps=max_steps, saveat=saveat or diffrax.SaveAt(t1=True), **kwargs)


# -- benchmarks ----------------------------------------------------------------------
def bench_vdp(repeats: int) -> None:
    blk = VanDerPol(mu=1.0)
    ctx = blk.create_context()
    opts = jx.SimulatorOptions(rtol=1e-6, atol=1e-8)
    f = jax.jit(lambda y0, mu: diffrax_solve(lambda t, y, a: jnp.array([y[1], a * (1 - y[0] ** 2) * y[1] - y[0]]),
                                             y0, 20.0, diffrax.Dopri5(), 1e-6, 1e-8, args=mu).ys)
    y0 = jnp.array([2.0, 0.0])
    ours, dfx = median_times(
        # A host run's results are NumPy arrays (ready when simulate returns).
        [lambda: jx.simulate(blk, ctx, (0.0, 20.0), options=opts).context.continuous_state,
         lambda: f(y0, 1.0).block_until_ready()], 50 * repeats)  # ~0.1 ms a call: many rounds are cheap
    sp = median_time(lambda: solve_ivp(lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], (0, 20), [2.0, 0.0],
                                       method="RK45", rtol=1e-6, atol=1e-8), max(3, repeats // 5))
    row("VdP mu=1 [0,20] simulate (ms)", f"{ours * 1e3:.2f}")
    row("  raw diffrax Dopri5, jitted (ms)", f"{dfx * 1e3:.2f}")
    row("  SciPy RK45 (ms)", f"{sp * 1e3:.2f}")
    row("  ratio simulate / diffrax (target <= 1.0)", f"{ours / dfx:.2f}")
    row("  speed-up vs SciPy RK45 (target >= 40)", f"{sp / ours:.0f}x")
    # Tsit5, the other explicit pair, against diffrax's Tsit5: time, steps and the error
    # at t = 20 against SciPy Radau at rtol 1e-12, with Dopri5's for comparison.
    ref = solve_ivp(lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], (0, 20), [2.0, 0.0], method="Radau",
                    rtol=1e-12, atol=1e-14).y[:, -1]
    tsit = jx.SimulatorOptions(rtol=1e-6, atol=1e-8, ode_solver_method="tsit5")
    g = jax.jit(lambda y0, mu: diffrax_solve(lambda t, y, a: jnp.array([y[1], a * (1 - y[0] ** 2) * y[1] - y[0]]),
                                             y0, 20.0, diffrax.Tsit5(), 1e-6, 1e-8, args=mu).ys)
    ours_t, dfx_t = median_times(
        [lambda: jx.simulate(blk, ctx, (0.0, 20.0), options=tsit).context.continuous_state,
         lambda: g(y0, 1.0).block_until_ready()], 50 * repeats)
    runs = {name: jx.simulate(blk, ctx, (0.0, 20.0), options=o) for name, o in (("dopri5", opts), ("tsit5", tsit))}
    err = {name: np.max(np.abs(np.asarray(r.context.continuous_state) - ref)) for name, r in runs.items()}
    row("  Tsit5 simulate (ms), steps, max abs err at t=20", f"{ours_t * 1e3:.2f}  {runs['tsit5'].stats.accepted_steps}"
        f"  err {err['tsit5']:.1e}")
    row("  Dopri5 steps, max abs err at t=20", f"{runs['dopri5'].stats.accepted_steps}  err {err['dopri5']:.1e}")
    row("  raw diffrax Tsit5, jitted (ms)", f"{dfx_t * 1e3:.2f}")
    row("  ratio Tsit5 simulate / diffrax Tsit5", f"{ours_t / dfx_t:.2f}")


def bench_stiff(repeats: int) -> None:
    cases = [
        ("Robertson [0,1e5]", Robertson(), lambda t, y, a: rober(t, y), np.array([1.0, 0.0, 0.0]), 1e5,
         rober_np, 1e-6, 1e-10),
        ("VdP mu=1000 [0,3000]", VanDerPol(mu=1000.0), lambda t, y, a: jnp.array([y[1], 1000 * (1 - y[0] ** 2) * y[1] - y[0]]),
         np.array([2.0, 0.0]), 3000.0, lambda t, y: [y[1], 1000 * (1 - y[0] ** 2) * y[1] - y[0]], 1e-6, 1e-6),
    ]
    for name, blk, f_jax, y0, tf, f_np, rtol, atol in cases:
        ref = solve_ivp(f_np, (0, tf), y0, method="Radau", rtol=1e-10, atol=1e-14 if tf > 1e4 else 1e-10).y[:, -1]
        ctx = blk.create_context()
        opts = jx.SimulatorOptions(ode_solver_method="bdf", rtol=rtol, atol=atol)
        res = jx.simulate(blk, ctx, (0.0, tf), options=opts)
        err_ours = np.max(np.abs(np.asarray(res.context.continuous_state) - ref) / (np.abs(ref) + 1e-12))
        solve = jax.jit(lambda y: diffrax_solve(f_jax, y, tf, diffrax.Kvaerno5(), rtol, atol).ys[-1])
        yk = solve(jnp.asarray(y0))
        err_k = np.max(np.abs(np.asarray(yk) - ref) / (np.abs(ref) + 1e-12))
        ls_res = solve_ivp(f_np, (0, tf), y0, method="LSODA", rtol=rtol, atol=atol)
        err_l = np.max(np.abs(ls_res.y[:, -1] - ref) / (np.abs(ref) + 1e-12))
        # The three in alternation (these rows moved by 2x between runs when timed apart).
        ours, kv, ls = median_times(
            [lambda: jx.simulate(blk, ctx, (0.0, tf), options=opts).context.continuous_state,
             lambda: solve(jnp.asarray(y0)).block_until_ready(),
             lambda: solve_ivp(f_np, (0, tf), y0, method="LSODA", rtol=rtol, atol=atol)], repeats)
        # The same solver at a tenth of the tolerance, to compare at matched error.
        tight = jx.SimulatorOptions(ode_solver_method="bdf", rtol=rtol / 10, atol=atol / 10)
        res_t = jx.simulate(blk, ctx, (0.0, tf), options=tight)
        err_t = np.max(np.abs(np.asarray(res_t.context.continuous_state) - ref) / (np.abs(ref) + 1e-12))
        ours_t = median_time(lambda: jx.simulate(blk, ctx, (0.0, tf), options=tight).context.continuous_state,
                             repeats)
        row(f"{name} BDF (ms), max rel err vs Radau 1e-10", f"{ours * 1e3:.2f}  err {err_ours:.1e}")
        row("  BDF at rtol/10 (ms), err", f"{ours_t * 1e3:.2f}  err {err_t:.1e}")
        row("  diffrax Kvaerno5 + PID (ms), err", f"{kv * 1e3:.2f}  err {err_k:.1e}")
        row("  SciPy LSODA (ms), err", f"{ls * 1e3:.2f}  err {err_l:.1e}")
        row("  ratio BDF / Kvaerno5 (target <= 1.0)", f"{ours / kv:.2f}")
        row("  ratio BDF / LSODA (target <= 2.0)", f"{ours / ls:.2f}")


def bench_ball(repeats: int) -> None:
    blk = Ball()
    ctx = blk.create_context()
    rec = {"x": blk.output_ports[0]}
    res = jx.simulate(blk, ctx, (0.0, 8.0), recorded_signals=rec)
    t = res.time
    ours_times = t[1:][np.diff(t) == 0]
    v = np.sqrt(2 * 9.81 * 5.0)
    exact = [v / 9.81]
    for k in range(1, 20):
        exact.append(exact[-1] + 2 * v * 0.85**k / 9.81)
    exact = np.array(exact)[: len(ours_times)]

    def scipy_ball():
        def hit(t, y):
            return y[0]

        hit.terminal, hit.direction = True, -1
        t0, y, times = 0.0, [5.0, 0.0], []
        while t0 < 8.0:
            sol = solve_ivp(lambda t, y: [y[1], -9.81], (t0, 8.0), y, events=hit, rtol=1e-6, atol=1e-8)
            if sol.status == 1:
                t0 = sol.t_events[0][0]
                times.append(t0)
                y = [0.0, -0.85 * sol.y_events[0][0][1]]
            else:
                break
        return np.array(times)

    sp_times = scipy_ball()
    ours_fn = lambda: jx.simulate(blk, ctx, (0.0, 8.0), recorded_signals=rec)  # noqa: E731
    # Rounds of 20 of our calls and one SciPy run, so both meet the same phases of the machine.
    ours, sp = median_times_blocked(ours_fn, scipy_ball, 5 * repeats, 20)
    # Back to back, our run finds its ~1000 kernels' code and data in the caches; run in
    # alternation with SciPy's Python, it does not. Both are real uses: both are shown.
    ours_cold, _ = median_times([ours_fn, scipy_ball], repeats)
    row("Bouncing ball [0,8] simulate with recording (ms)", f"{ours * 1e3:.2f}")
    row("  SciPy solve_ivp + events + restarts (ms)", f"{sp * 1e3:.2f}")
    row("  speed-up (target >= 50)", f"{sp / ours:.0f}x")
    row("  ours alternating with SciPy, cold caches (ms)", f"{ours_cold * 1e3:.2f}")
    row("  max event-time error: ours / SciPy (s)",
        f"{np.max(np.abs(ours_times - exact)):.1e} / {np.max(np.abs(sp_times[: len(exact)] - exact)):.1e}")


def bench_batch(repeats: int) -> None:
    builder = jx.DiagramBuilder()
    plant = builder.add(SpringMass(name="plant"))
    diagram = builder.build()
    masses = np.linspace(0.5, 2.0, 1000)
    rec = {"x": plant.output_ports[0]}
    def batch():
        return jx.simulate_batch(diagram, (0.0, 5.0), {"plant.mass": masses}, recorded_signals=rec)

    def one(m):
        sol = diffrax_solve(lambda t, y, a: jnp.array([y[1], -(10.0 * y[0] + 0.1 * y[1]) / a]), jnp.array([1.0, 0.0]),
                            5.0, diffrax.Dopri5(), 1e-6, 1e-8, args=m,
                            saveat=diffrax.SaveAt(steps=True))
        return sol.ys

    f = jax.jit(jax.vmap(one))
    dfx = median_time(lambda: f(jnp.asarray(masses)).block_until_ready(), max(3, repeats // 3))

    def scipy_loop():
        for m in masses:
            solve_ivp(lambda t, y: [y[1], -(10.0 * y[0] + 0.1 * y[1]) / m], (0, 5), [1.0, 0.0], rtol=1e-6, atol=1e-8)

    def scipy_stacked():
        # All members as one 2000-dimensional system: one step size for all (the peer).
        def f(t, y):
            x, v = y[:1000], y[1000:]
            return np.concatenate([v, -(10.0 * x + 0.1 * v) / masses])

        solve_ivp(f, (0, 5), np.concatenate([np.ones(1000), np.zeros(1000)]), rtol=1e-6, atol=1e-8)

    # The SciPy loop takes seconds: three rounds, each with a few batch calls beside it
    # (the batch's median is over its calls; one slow phase then hits both).
    ours, sp = median_times_blocked(batch, scipy_loop, rounds=3, block=max(3, repeats // 3))
    ours_alt, stacked = median_times([batch, scipy_stacked], repeats)
    row("1000-member spring-mass batch [0,5] simulate_batch (ms)", f"{ours * 1e3:.1f}")
    row("  diffrax under jax.vmap, every step saved (ms)", f"{dfx * 1e3:.1f}")
    row("  SciPy loop (ms)", f"{sp * 1e3:.0f}")
    row("  ratio simulate_batch / diffrax vmap (target <= 1.5)", f"{ours / dfx:.2f}")
    row("  speed-up vs SciPy loop (target >= 100)", f"{sp / ours:.0f}x")
    row("  ours / one stacked 2000-dim SciPy RK45 solve, alternating (ms)", f"{ours_alt * 1e3:.1f} / {stacked * 1e3:.1f}")
    row("  ratio ours / stacked SciPy (target <= 1.0)", f"{ours_alt / stacked:.2f}")


def bench_grad(repeats: int) -> None:
    sd = SpringMass()
    opts = jx.SimulatorOptions(enable_autodiff=True)

    def loss(theta):
        ctx = sd.create_context()
        ctx.parameters["k"], ctx.parameters["c"] = theta[0], theta[1]
        return jnp.sum(jx.simulate(sd, ctx, (0.0, 1.5), options=opts).context.continuous_state ** 2)

    g = jax.jit(jax.grad(loss))
    theta = jnp.array([4.0, 0.5])

    def dloss(theta):
        sol = diffrax_solve(lambda t, y, a: jnp.array([y[1], -(a[0] * y[0] + a[1] * y[1])]), jnp.array([1.0, 0.0]),
                            1.5, diffrax.Dopri5(), 1e-6, 1e-8, args=theta, max_steps=4096,
                            adjoint=diffrax.RecursiveCheckpointAdjoint())
        return jnp.sum(sol.ys[-1] ** 2)

    gd = jax.jit(jax.grad(dloss))
    ours, dfx = median_times([lambda: g(theta).block_until_ready(), lambda: gd(theta).block_until_ready()],
                             5 * repeats)
    np.testing.assert_allclose(g(theta), gd(theta), rtol=1e-4)
    row("Reverse-mode grad, spring-damper 1.5 s, w.r.t. (k, c) (ms)", f"{ours * 1e3:.2f}")
    row("  diffrax jax.grad, RecursiveCheckpointAdjoint (ms)", f"{dfx * 1e3:.2f}")
    row("  ratio (target <= 1.5)", f"{ours / dfx:.2f}")


def bench_host(repeats: int) -> None:
    """The rows where the host path or a peer led: each of ours beside the same work jitted,
    or beside its peer, in alternation."""
    # Van der Pol: a plain simulate against the same call inside the user's jit.
    blk = VanDerPol(mu=1.0)
    ctx = blk.create_context()
    opts = jx.SimulatorOptions(rtol=1e-6, atol=1e-8)

    def vdp_jit_fn(mu):
        c = blk.create_context()
        c.parameters["mu"] = mu
        return jx.simulate(blk, c, (0.0, 20.0), options=opts).context.continuous_state

    vdp_jit = jax.jit(vdp_jit_fn)
    mu = jnp.asarray(1.0)
    plain, jitted = median_times([lambda: jx.simulate(blk, ctx, (0.0, 20.0), options=opts).context.continuous_state,
                                  lambda: vdp_jit(mu).block_until_ready()], 50 * repeats)
    row("VdP mu=1 [0,20]: plain simulate / inside jax.jit (ms)", f"{plain * 1e3:.3f} / {jitted * 1e3:.3f}")
    row("  ratio plain / jitted (host-path overhead)", f"{plain / jitted:.2f}")

    # Bouncing ball over [0, 8] inside jit (no recording) against the plain host call.
    ball = Ball()

    def ball_fn(e):
        c = ball.create_context()
        c.parameters["e"] = e
        return jx.simulate(ball, c, (0.0, 8.0)).context.continuous_state

    ball_jit = jax.jit(ball_fn)
    e = jnp.asarray(0.85)
    bctx = ball.create_context()
    bj, bp = median_times([lambda: ball_jit(e).block_until_ready(),
                           lambda: jx.simulate(ball, bctx, (0.0, 8.0)).context.continuous_state], 50 * repeats)
    row("Bouncing ball [0,8] inside jax.jit / plain simulate (ms)", f"{bj * 1e3:.3f} / {bp * 1e3:.3f}")

    # The seed's 1000-member batch: the whole call against its compiled runner alone.
    from jaxonomy.simulation import batch as batch_module

    builder = jx.DiagramBuilder()
    plant = builder.add(SpringMass(name="plant"))
    diagram = builder.build()
    masses = np.linspace(0.5, 2.0, 1000)
    rec = {"x": plant.output_ports[0]}
    bopts = jx.SimulatorOptions(max_major_steps=200)

    def batch():
        return jx.simulate_batch(diagram, (0.0, 5.0), {"plant.mass": masses}, options=bopts, recorded_signals=rec)

    seen = {}
    runner_of = batch_module._runner

    def spy(program, param_slots, state_slots, *rest):
        run = runner_of(program, param_slots, state_slots, *rest)

        def call(*args):
            seen["run"], seen["args"] = run, args
            return run(*args)
        return call

    batch_module._runner = spy
    try:
        batch()
    finally:
        batch_module._runner = runner_of
    run, args = seen["run"], seen["args"]
    whole, compiled = median_times([batch, lambda: jax.block_until_ready(run(*args))], repeats)
    row("1000-member batch: simulate_batch / its compiled runner alone (ms)", f"{whole * 1e3:.1f} / {compiled * 1e3:.1f}")
    row("  host work of the call (ms)", f"{(whole - compiled) * 1e3:.1f}")

    # The seed's Example 3: reverse-mode gradient of the spring-damper, max_major_steps=200.
    sd = SpringMass()
    gopts = jx.SimulatorOptions(enable_autodiff=True, max_major_steps=200)

    def loss(theta):
        c = sd.create_context()
        c.parameters["k"], c.parameters["c"] = theta[0], theta[1]
        return jnp.sum(jx.simulate(sd, c, (0.0, 1.5), options=gopts).context.continuous_state ** 2)

    def dloss(theta):
        sol = diffrax_solve(lambda t, y, a: jnp.array([y[1], -(a[0] * y[0] + a[1] * y[1])]), jnp.array([1.0, 0.0]),
                            1.5, diffrax.Dopri5(), 1e-6, 1e-8, args=theta, max_steps=4096,
                            adjoint=diffrax.RecursiveCheckpointAdjoint())
        return jnp.sum(sol.ys[-1] ** 2)

    g, gd = jax.jit(jax.grad(loss)), jax.jit(jax.grad(dloss))
    theta = jnp.array([4.0, 0.5])
    np.testing.assert_allclose(g(theta), gd(theta), rtol=1e-4)
    ours, dfx = median_times([lambda: g(theta).block_until_ready(), lambda: gd(theta).block_until_ready()],
                             10 * repeats)
    row("Reverse-mode grad, spring-damper, max_major_steps=200 / diffrax (ms)", f"{ours * 1e3:.3f} / {dfx * 1e3:.3f}")
    row("  ratio (target <= 1.0)", f"{ours / dfx:.2f}")


_MEMORY_SCRIPT = r"""
import sys, jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, jaxonomy as jx
n = 1000
class Chain(jx.LeafSystem):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.declare_dynamic_parameter("k", 1.0)
        x0 = jnp.concatenate([jnp.linspace(0, 1, n), jnp.zeros(n)])
        self.declare_continuous_state(default_value=x0, ode=self._ode)
    def _ode(self, t, s, k):
        x, v = s.continuous_state[:n], s.continuous_state[n:]
        xl = jnp.concatenate([jnp.zeros(1), x[:-1]]); xr = jnp.concatenate([x[1:], jnp.zeros(1)])
        return jnp.concatenate([v, k * (xl - 2 * x + xr)])
blk = Chain()
opts = jx.SimulatorOptions(ode_solver_method="rk4", max_minor_step_size=1e-3, enable_autodiff=sys.argv[1] == "grad",
                           max_steps=10050)
def final(k):
    ctx = blk.create_context(); ctx.parameters["k"] = k
    return jnp.sum(jx.simulate(blk, ctx, (0.0, 10.0), options=opts).context.continuous_state ** 2)
if sys.argv[1] == "grad":
    out = jax.jit(jax.grad(final))(1.0)
else:
    out = jax.jit(final)(1.0)
jax.block_until_ready(out)
# VmHWM: this process's own peak (ru_maxrss would include the parent's RSS at fork).
print(next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")))
"""


def bench_memory() -> None:
    peaks = {}
    for mode in ("forward", "grad"):
        out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, mode], capture_output=True, text=True, check=True)
        peaks[mode] = int(out.stdout.strip().splitlines()[-1]) / 1024
    row("Memory, 1000-state chain, 10,000 RK4 steps: peak RSS forward (MiB)", f"{peaks['forward']:.0f}")
    row("  peak RSS reverse-mode gradient (MiB)", f"{peaks['grad']:.0f}")
    row("  ratio (target <= 3)", f"{peaks['grad'] / peaks['forward']:.2f}")


_LATENCY_SCRIPT = r"""
import time, sys
t0 = time.perf_counter()
import jax
t1 = time.perf_counter()
import jaxonomy as jx
t2 = time.perf_counter()
import jax.numpy as jnp
class VanDerPol(jx.LeafSystem):
    def __init__(self, mu=1.0, **kw):
        super().__init__(**kw)
        self.declare_dynamic_parameter("mu", mu)
        self.declare_continuous_state(default_value=jnp.array([0.0, 2.0]), ode=self._ode)
        self.declare_continuous_state_output(name="x")
    def _ode(self, time, state, mu):
        x = state.continuous_state
        return jnp.array([x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]])
b = jx.DiagramBuilder(); vdp = b.add(VanDerPol(name="vdp")); d = b.build()
rec = {"x": vdp.output_ports[0]}
jx.simulate(d, d.create_context(), (0.0, 20.0), recorded_signals=rec)
t3 = time.perf_counter()
ctx = d.create_context().with_parameters({"vdp.mu": 1.7})
ts = []
for mu in (1.1, 1.2, 1.3, 1.4, 1.5):
    s = time.perf_counter()
    jx.simulate(d, d.create_context().with_parameters({"vdp.mu": mu}), (0.0, 20.0), recorded_signals=rec)
    ts.append(time.perf_counter() - s)
ts.sort()
import ml_dtypes
print(t1 - t0, t2 - t1, t3 - t0, ts[len(ts) // 2], ml_dtypes.__version__)
"""


def bench_latency() -> None:
    out = subprocess.run([sys.executable, "-c", _LATENCY_SCRIPT], capture_output=True, text=True, check=True)
    *times, ml_dtypes_version = out.stdout.split()
    imp_jax, imp_jx, first, second = map(float, times)
    row(f"Latency: import jax (s), with ml_dtypes {ml_dtypes_version}", f"{imp_jax:.2f}")
    row("  import jaxonomy after jax (s, target <= 0.3)", f"{imp_jx:.2f}")
    row("  fresh process to first VdP simulate done (s, target <= 2)", f"{first:.2f}")
    row("  second simulate, new mu, no user jit (ms, target <= 5)", f"{second * 1e3:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", help="write the table as JSON to this file")
    parser.add_argument("--only", help="run one group: vdp, stiff, ball, batch, grad, host, memory, latency")
    args = parser.parse_args()
    repeats = 5 if args.quick else 21
    print(f"jax {jax.__version__}, diffrax {diffrax.__version__}, cores {os.cpu_count()}")
    groups = {"vdp": lambda: bench_vdp(repeats), "stiff": lambda: bench_stiff(repeats),
              "ball": lambda: bench_ball(repeats), "batch": lambda: bench_batch(repeats),
              "grad": lambda: bench_grad(repeats), "host": lambda: bench_host(repeats), "memory": bench_memory, "latency": bench_latency}
    for name, run in groups.items():
        if args.only in (None, name):
            run()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(ROWS, fh, indent=1)


if __name__ == "__main__":
    main()
