"""MCP server performance, one run: the numbers the server promises, printed as a table.

    python bench/bench_mcp.py

- list_blocks latency (in-memory client), median and max of 50 calls (target <= 50 ms)
- server start to first answer over stdio, `jaxonomy-mcp` as a subprocess (target <= 3 s)
- build, simulate and plot a 5-block model: cold, then warm with new parameter values (targets 4 s, 300 ms)
- fit_parameters on a first-order plant, 2 parameters, 200 samples (target <= 5 s), and the number of
  simulations against a finite-difference L-BFGS-B fit reaching the same loss (target >= 5x fewer)
- list_blocks latency while 8 simulations run (target <= 200 ms)
"""

from __future__ import annotations

import os
import pathlib
import platform
import shutil
import statistics
import sys
import time

import anyio
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")

from mcp import Client, StdioServerParameters  # noqa: E402

from mcp_server import Limits, build_server  # noqa: E402

ROWS: list[tuple[str, str, str, str]] = []


def row(what: str, value: float, unit: str, target: str, ok: bool) -> None:
    ROWS.append((what, f"{value:.3g} {unit}", target, "ok" if ok else "MISSED"))


async def call(client, tool: str, /, **arguments):
    result = await client.call_tool(tool, arguments)
    if result.is_error:
        raise RuntimeError(f"{tool}: {result.content[0].text}")
    return result.structured_content


async def five_block_model(client, kp: float = 10.0) -> str:
    mid = (await call(client, "create_model", name="bench"))["model_id"]
    blocks = [("ref", "Step", {"step_time": 0.5}), ("err", "Adder", {"n_in": 2, "operators": "+-"}),
              ("pid", "PID", {"kp": kp, "ki": 5.0, "kd": 2.0}),
              ("plant", "TransferFunction", {"num": [1.0], "den": [1.0, 0.5, 2.0]}),
              ("sensor", "Gain", {"gain": 1.0})]
    for name, block_type, params in blocks:
        await call(client, "add_block", model_id=mid, block_type=block_type, name=name, parameters=params)
    for src, dst in [("ref.0", "err.0"), ("sensor.0", "err.1"), ("err.0", "pid.0"), ("pid.0", "plant.0"),
                     ("plant.0", "sensor.0")]:
        await call(client, "connect", model_id=mid, source=src, target=dst)
    return mid


async def bench_list_blocks() -> None:
    async with Client(build_server()) as client:
        await call(client, "list_blocks")
        times = []
        for _ in range(50):
            t0 = time.perf_counter()
            await call(client, "list_blocks")
            times.append(time.perf_counter() - t0)
    med, worst = statistics.median(times) * 1e3, max(times) * 1e3
    row("list_blocks latency (median of 50)", med, "ms", "<= 50 ms", med <= 50)
    row("list_blocks latency (max of 50)", worst, "ms", "<= 50 ms", worst <= 50)


async def bench_start() -> None:
    script = shutil.which("jaxonomy-mcp", path=str(pathlib.Path(sys.executable).parent))
    command, args = (script, []) if script else (sys.executable, ["-m", "mcp_server"])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("JAXONOMY_MCP_COMPILE_CACHE", None)
    t0 = time.perf_counter()
    async with Client(StdioServerParameters(command=command, args=args, env=env, cwd=str(ROOT))) as client:
        await call(client, "list_blocks", category="sources")
        elapsed = time.perf_counter() - t0
    row("server start to first answer (stdio)", elapsed, "s", "<= 3 s", elapsed <= 3.0)


async def bench_build_simulate() -> None:
    async with Client(build_server()) as client:
        t0 = time.perf_counter()
        mid = await five_block_model(client)
        first = await call(client, "simulate", model_id=mid, stop_time=10.0, signals=["plant.out_0", "pid.out_0"])
        cold = time.perf_counter() - t0
        warm = []
        for kp in (12.0, 14.0, 16.0):
            t0 = time.perf_counter()
            await call(client, "set_parameters", model_id=mid, block="pid", parameters={"kp": kp})
            again = await call(client, "simulate", model_id=mid, stop_time=10.0,
                               signals=["plant.out_0", "pid.out_0"])
            warm.append(time.perf_counter() - t0)
            assert not again["recompiled"]
    assert first["recompiled"]
    row("build + simulate + plot, 5 blocks, cold", cold, "s", "<= 4 s", cold <= 4.0)
    w = statistics.median(warm) * 1e3
    row("set_parameters + simulate + plot, warm (median of 3)", w, "ms", "<= 300 ms", w <= 300)


def _fit_data():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 10.0, 200)
    y = np.where(t > 0.5, 2.5 * (1 - np.exp(-(t - 0.5) / 1.8)), 0.0) + 0.03 * rng.standard_normal(t.size)
    return t, y


FIRST_ORDER = {"states": ["y"], "equations": ["(K*u - y)/tau"], "inputs": ["u"], "parameters": {"K": 1.0, "tau": 1.0}}


async def bench_fit() -> tuple[float, int]:
    t, y = _fit_data()
    async with Client(build_server()) as client:
        mid = (await call(client, "create_model", name="fit"))["model_id"]
        await call(client, "add_block", model_id=mid, block_type="Step", name="u", parameters={"step_time": 0.5})
        await call(client, "add_block", model_id=mid, block_type="ExpressionODE", name="plant",
                   parameters=FIRST_ORDER)
        await call(client, "connect", model_id=mid, source="u.0", target="plant.u")
        t0 = time.perf_counter()
        fit = await call(client, "fit_parameters", model_id=mid, parameters=["plant.K", "plant.tau"],
                         data={"time": t.tolist(), "plant.out_0[0]": y.tolist()},
                         bounds={"plant.tau": [0.01, None]})
        elapsed = time.perf_counter() - t0
    row("fit_parameters, 2 parameters, 200 samples", elapsed, "s", "<= 5 s", elapsed <= 5.0)
    return fit["loss_final"], fit["simulations"]


def finite_difference_fit(target_loss: float, scheme: str = "2-point") -> int:
    """Simulations an L-BFGS-B fit with finite-difference gradients (`scheme`, as scipy's `jac`) needs to
    reach `target_loss`."""
    import jax
    import jax.numpy as jnp
    import scipy.optimize

    import jaxonomy as jx
    from jaxonomy.models.build import build_diagram, find_output_port
    from jaxonomy.models.spec import BlockSpec, ConnectionSpec, ModelSpec

    spec = ModelSpec(name="fd", blocks=[BlockSpec(type="Step", name="u", parameters={"step_time": 0.5}),
                                        BlockSpec(type="ExpressionODE", name="plant", parameters=FIRST_ORDER)],
                     connections=[ConnectionSpec(source="u.0", target="plant.u")])
    diagram = build_diagram(spec)
    context = diagram.create_context()
    port = find_output_port(diagram, "plant.out_0")
    t, y = _fit_data()
    t_data, y_data = jnp.asarray(t), jnp.asarray(y)
    options = jx.SimulatorOptions(max_steps=50_000, buffer_length=4096, max_minor_step_size=2.0 ** -6)

    @jax.jit
    def loss(theta):
        ctx = context.with_parameters({"plant.K": theta[0], "plant.tau": theta[1]})
        res = jx.simulate(diagram, ctx, (0.0, 10.0), options, recorded_signals={"y": port})
        return jnp.mean((jnp.interp(t_data, res.time, res.outputs["y"][:, 0]) - y_data) ** 2)

    count = {"n": 0, "reached": None}

    def fun(theta):
        count["n"] += 1
        value = float(loss(jnp.asarray(theta)))
        if count["reached"] is None and value <= target_loss * (1 + 1e-3):
            count["reached"] = count["n"]
        return value

    scipy.optimize.minimize(fun, np.array([1.0, 1.0]), method="L-BFGS-B", jac=scheme,
                            bounds=[(None, None), (0.01, None)], options={"maxiter": 500})
    return count["reached"] or count["n"]


async def bench_concurrent() -> None:
    async with Client(build_server(Limits(worker_threads=2))) as client:
        models = [await five_block_model(client, kp=5.0 + k) for k in range(8)]
        await call(client, "list_blocks")
        latencies: list[float] = []
        running = {"n": 0}

        async def simulate(mid: str, k: int):
            running["n"] += 1
            # A different stop-time octave per model: each run compiles its own program.
            await call(client, "simulate", model_id=mid, stop_time=10.0 * 2 ** k)
            running["n"] -= 1

        async def probe():
            await anyio.sleep(0.2)
            while running["n"] > 0:
                t0 = time.perf_counter()
                await call(client, "list_blocks", query="integrator")
                latencies.append(time.perf_counter() - t0)
                await anyio.sleep(0.05)

        async with anyio.create_task_group() as tg:
            for k, mid in enumerate(models):
                tg.start_soon(simulate, mid, k)
            tg.start_soon(probe)
    worst = max(latencies) * 1e3 if latencies else float("nan")
    row(f"list_blocks while 8 simulations run (max of {len(latencies)})", worst, "ms", "<= 200 ms", worst <= 200)


async def main() -> None:
    await bench_list_blocks()
    await bench_start()
    await bench_build_simulate()
    loss, simulations = await bench_fit()
    row("fit: simulations with exact gradients", simulations, "", "", True)
    for scheme in ("2-point", "3-point"):
        fd = finite_difference_fit(loss, scheme)
        row(f"fit: simulations, {scheme} finite differences, same loss", fd, "", "", True)
        row(f"fit: {scheme} FD / exact-gradient simulations", fd / simulations, "x", ">= 5x", fd / simulations >= 5)
    await bench_concurrent()


if __name__ == "__main__":
    anyio.run(main)
    import jax

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nMCP server benchmark ({platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {load:.1f}, Python {platform.python_version()}, jax {jax.__version__})\n")
    width = max(len(r[0]) for r in ROWS)
    print(f"{'measure':{width}}  {'value':>12}  {'target':>10}  result")
    for what, value, target, ok in ROWS:
        print(f"{what:{width}}  {value:>12}  {target:>10}  {ok}")
