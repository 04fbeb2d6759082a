"""Linearisation benchmark: jaxonomy's exact Jacobians beside python-control's finite differences.

The model is a diagram of ten coupled nonlinear pendulums (20 states): block i
reads the angles of its neighbours, block 0 has an external torque and block
9's angle is the output. python-control's `linearize` (finite differences on a
`NonlinearIOSystem`) is timed on the same model twice: with the right-hand side
written in NumPy (its natural use), and calling jaxonomy's compiled
right-hand side. Each row is a median over repeats, after a warm-up; the cold
jaxonomy call (tracing and compiling the Jacobian) is reported separately.

Run: `.venv/bin/python bench/bench_linearize.py` (add `--quick` for fewer repeats).
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import control  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxonomy as jx  # noqa: E402
from jaxonomy.analysis import linearize, open_loop  # noqa: E402
from timing import median_time  # noqa: E402

N_BODIES = 10  # 20 states; `--bodies N` for another size
G_L, DAMP, K_COUPLE = 9.81, 0.1, 2.0


class CoupledPendulum(jx.LeafSystem):
    """theta'' = -g/L sin(theta) - b theta' + k (sin(left - theta) + sin(right - theta)) + torque."""

    def __init__(self, theta0=0.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port("left")
        self.declare_input_port("right")
        self.declare_input_port("torque")
        self.declare_continuous_state(default_value=jnp.array([theta0, 0.0]), ode=self._ode)
        self.declare_output_port(lambda t, s, *u: s.continuous_state[0], requires_inputs=False, name="angle")

    def _ode(self, time, state, left, right, torque):
        th, w = state.continuous_state
        acc = -G_L * jnp.sin(th) - DAMP * w + K_COUPLE * (jnp.sin(left - th) + jnp.sin(right - th)) + torque
        return jnp.array([w, acc])


def build():
    from jaxonomy.library import Constant

    b = jx.DiagramBuilder()
    bodies = [b.add(CoupledPendulum(theta0=0.1 * i, name=f"p{i}")) for i in range(N_BODIES)]
    wall = b.add(Constant(0.0, name="wall"))
    for i, p in enumerate(bodies):
        left = bodies[i - 1].output_ports[0] if i > 0 else wall.output_ports[0]
        right = bodies[i + 1].output_ports[0] if i < N_BODIES - 1 else wall.output_ports[0]
        b.connect(left, p.input_ports[0])
        b.connect(right, p.input_ports[1])
        if i > 0:
            b.connect(wall.output_ports[0], p.input_ports[2])
    b.export_input(bodies[0].input_ports[2], "torque")
    b.export_output(bodies[-1].output_ports[0], "angle")
    return b.build()


def numpy_rhs(t, x, u, params):
    th, w = x[0::2], x[1::2]
    left = np.concatenate([[0.0], th[:-1]])
    right = np.concatenate([th[1:], [0.0]])
    torque = np.zeros(N_BODIES)
    torque[0] = u[0]
    acc = -G_L * np.sin(th) - DAMP * w + K_COUPLE * (np.sin(left - th) + np.sin(right - th)) + torque
    out = np.empty(2 * N_BODIES)
    out[0::2], out[1::2] = w, acc
    return out


def main() -> None:
    global N_BODIES
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--bodies", type=int, default=N_BODIES)
    args = parser.parse_args()
    repeats = 5 if args.quick else 30
    N_BODIES = args.bodies

    diagram = build()
    ctx = diagram.create_context()
    u0 = 0.3

    t = time.perf_counter()
    lin = linearize(diagram, ctx, u0=u0)
    cold = time.perf_counter() - t
    warm = median_time(lambda: linearize(diagram, ctx, u0=u0), repeats)

    model = open_loop(diagram, ctx, u0=u0)
    x0 = np.asarray(model.x0)
    f_jit = jax.jit(model.f)
    f_jit(model.x0, model.u0)

    def jax_rhs(t, x, u, params):
        return np.asarray(f_jit(jnp.asarray(x), jnp.asarray(u)))

    np.testing.assert_allclose(numpy_rhs(0, x0, [u0], None), jax_rhs(0, x0, [u0], None), atol=1e-12)
    sys_np = control.nlsys(numpy_rhs, lambda t, x, u, p: x[[2 * N_BODIES - 2]], states=2 * N_BODIES, inputs=1,
                           outputs=1)
    sys_jx = control.nlsys(jax_rhs, lambda t, x, u, p: x[[2 * N_BODIES - 2]], states=2 * N_BODIES, inputs=1,
                           outputs=1)
    t_np = median_time(lambda: control.linearize(sys_np, x0, [u0]), repeats)
    t_jx = median_time(lambda: control.linearize(sys_jx, x0, [u0]), repeats)
    fd = control.linearize(sys_np, x0, [u0])
    err = float(np.max(np.abs(np.asarray(fd.A) - lin.A)))

    print(f"linearize of a {x0.size}-state diagram ({N_BODIES} coupled pendulums), median of {repeats}")
    print(f"{'jaxonomy linearize, first call (trace + compile)':<58} {cold * 1e3:9.2f} ms")
    print(f"{'jaxonomy linearize, compiled':<58} {warm * 1e3:9.2f} ms")
    print(f"{'python-control linearize, NumPy right-hand side':<58} {t_np * 1e3:9.2f} ms")
    print(f"{'python-control linearize, jaxonomy compiled right-hand side':<58} {t_jx * 1e3:9.2f} ms")
    print(f"{'time ratio jaxonomy (compiled) / python-control (NumPy)':<58} {warm / t_np:9.2f} x")
    print(f"{'time ratio jaxonomy (compiled) / python-control (same rhs)':<58} {warm / t_jx:9.2f} x")
    print(f"{'time ratio jaxonomy (first call) / python-control (NumPy)':<58} {cold / t_np:9.2f} x")
    print(f"{'max |A_fd - A_exact| (finite-difference error)':<58} {err:9.2e}")


if __name__ == "__main__":
    main()
