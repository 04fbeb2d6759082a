"""Resources and prompts: what an agent reads before it calls tools.

Resources
- `jaxonomy://skill`: SKILL.md, how to use the tools (names of signals, pitfalls, worked sessions).
- `jaxonomy://blocks`: the block types usable over MCP, by category; `jaxonomy://blocks/{block_type}`: one
  block's reference (parameters with types, defaults and units, ports, example), the section of
  docs/blocks.md, generated from the block's own metadata.
- `jaxonomy://answers/{tool}`: the JSON schema of a tool's answer, every field described (tools/list
  leaves answer schemas out to stay small; see `mcp_server/tools/arguments.py`).

Prompts: the six canonical tasks (`CANONICAL_TASKS`), each the task and the short plan that does it; the
transcript of the same name in transcripts/ replays that plan in the test suite.
"""

from __future__ import annotations

import json
import pathlib

from mcp.server import MCPServer
from mcp.server.mcpserver.exceptions import ResourceNotFoundError

__all__ = ["register", "CANONICAL_TASKS", "SKILL_PATH"]

SKILL_PATH = pathlib.Path(__file__).resolve().parents[1] / "SKILL.md"

# name: (title, the task and its plan); the plans use the names SKILL.md documents.
CANONICAL_TASKS: dict[str, tuple[str, str]] = {
    "task_pid_step": (
        "PID step response",
        "Simulate the unit step response of the plant 1/(s^2 + 0.5 s + 2) under PID control (kp=10, ki=5, "
        "kd=2, n=100; the reference steps at t=0.5 s) and report the final value, overshoot and settling time. "
        "Plan: import_model with the whole loop (Step ref, Adder err '+-', PID pid, TransferFunction plant), "
        "then simulate(signals=['plant.out_0']): its summary has overshoot_percent and settling_time, counted "
        "from start_time (the step)."),
    "task_lqr_pendulum": (
        "Linearise a pendulum and balance it with LQR from 10 degrees",
        "The pendulum theta'' = -g/L sin(theta) - b theta' + u (g=9.81, L=1, b=0.1) as an ExpressionODE. "
        "Linearise it upright (theta=pi), design an LQR (Q=diag(10, 1), R=1), close the loop and simulate from "
        "10 degrees off upright. Plan: import_model (pendulum fed by a Constant), linearize(inputs=["
        "'pendulum.u'], outputs=['pendulum.out_0'], operating_point={'states': {'pendulum': [3.14159, 0]}}) "
        "for A, B; import_model of the closed loop (Offset [-pi, 0] -> LinearQuadraticRegulator with that A, "
        "B, Q, R -> pendulum.u); get_model shows the LQR's gain K under 'derived'; simulate: theta settles "
        "at pi."),
    "task_fit_first_order": (
        "Fit a first-order plant to data",
        "Estimate K and tau of K/(tau s + 1) from a measured step response (step at 0.5 s). Plan: import_model "
        "(Step u, ExpressionODE plant with states ['y'], equations ['(K*u - y)/tau'], parameters K, tau), then "
        "fit_parameters(['plant.K', 'plant.tau'], data={'time': [...], 'plant.out_0': [...]}, bounds={"
        "'plant.tau': [0.01, null]}, apply=true)."),
    "task_bouncing_ball": (
        "Bouncing-ball bounce times",
        "A ball dropped from 1 m bounces with restitution 0.8; give the times of the bounces in 3 s. Plan: "
        "import_model (gravity Constant -> velocity Integrator with an external reset -> height Integrator; a "
        "Comparator height <= 0 triggers the reset to -0.8 v), then simulate: the velocity's jumps and "
        "jump_times are the bounces, events counts the resets."),
    "task_damping_sweep": (
        "Damping sweep of a mass-spring-damper",
        "For x'' + c x' + 4 x = 1 (unit force step), how do overshoot and settling time change over 50 values "
        "of the damping c from 0.2 to 6? Plan: import_model (ExpressionODE msd with parameter c), then one "
        "sweep(parameter='msd.c', values=[...50 values], signals=['msd.out_0[0]']): one batched run, a row of "
        "summaries per value."),
    "task_kalman_filter": (
        "Kalman filter on a noisy plant and its RMS error",
        "A lightly damped oscillator driven by a sine, its position measured every 0.05 s with noise sigma "
        "0.1; a discrete KalmanFilter estimates the state. Report the RMS error of the position estimate. "
        "Plan: import_model (plant, noise, sampled measurement, KalmanFilter), simulate, then compare_signals("
        "run_id, 'kf.out_0[0]', reference='plant.out_0[0]'): rms_difference is the RMS error, over every "
        "sample, without pulling samples."),
}


def register(server: MCPServer) -> None:
    from jaxonomy.library.docgen import block_markdown

    from .tools.catalog import mcp_blocks

    @server.resource("jaxonomy://skill", name="skill", title="How to use the Jaxonomy tools",
                     mime_type="text/markdown",
                     description="SKILL.md: the tools, signal names, pitfalls and worked sessions.")
    def skill() -> str:
        try:
            return SKILL_PATH.read_text()
        except OSError:
            raise ResourceNotFoundError("SKILL.md is not installed beside the server; see the project's SKILL.md") from None

    @server.resource("jaxonomy://blocks", name="blocks", title="Block types", mime_type="text/markdown",
                     description="The block types usable over MCP by category; jaxonomy://blocks/{block_type} "
                                 "has each one's reference.")
    def blocks() -> str:
        by_category: dict[str, list[str]] = {}
        for name, info in mcp_blocks().items():
            by_category.setdefault(info.category, []).append(name)
        lines = ["# Block types", ""]
        lines += [f"- {c}: " + ", ".join(sorted(names)) for c, names in sorted(by_category.items())]
        return "\n".join(lines) + "\n"

    @server.resource("jaxonomy://blocks/{block_type}", name="block", title="Block reference",
                     mime_type="text/markdown",
                     description="One block's parameters (type, default, unit), ports and example.")
    def block(block_type: str) -> str:
        usable = mcp_blocks()
        if block_type not in usable:
            raise ResourceNotFoundError(f"no block type '{block_type}' usable over MCP; jaxonomy://blocks lists them")
        return block_markdown(usable[block_type])

    @server.resource("jaxonomy://answers/{tool}", name="answer_schema", title="Answer schema of a tool",
                     mime_type="application/json",
                     description="The JSON schema of a tool's answer, every field described.")
    def answer_schema(tool: str) -> str:
        schemas = getattr(server, "answer_schemas", {})
        if tool not in schemas:
            raise ResourceNotFoundError(f"no tool '{tool}' with a structured answer; tools: {', '.join(sorted(schemas))}")
        return json.dumps(schemas[tool], separators=(",", ":"))

    for name, (title, text) in CANONICAL_TASKS.items():
        server.prompt(name=name, title=title, description=f"{title} (canonical task; transcripts/{name}.jsonl "
                                                          "replays it)")(_task(text))


def _task(text: str):
    def task() -> str:
        return text

    return task
