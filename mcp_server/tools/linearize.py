"""linearize: A, B, C, D at an operating point, with poles, damping and an optional Bode plot."""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import BaseModel, ConfigDict, Field

from jaxonomy.models.build import find_input_port, find_output_port, find_system

from ..plots import bode_plot
from ..runner import prepare
from ..schemas import Eigenvalue, LinearizationAnswer
from ..summaries import rnd, rnd_list
from ._common import READ_ONLY, ToolError, answer, heavy, session_of
from .models import ModelId

__all__ = ["register", "OperatingPointIn", "modal_data"]


class OperatingPointIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    time: float = Field(0.0, description="Time of the operating point (for time-varying blocks).")
    states: dict[str, Any] = Field(default_factory=dict, description="Continuous state per block, e.g. "
                                                                     "{'pendulum': [3.14159, 0.0]}.")
    inputs: dict[str, Any] = Field(default_factory=dict, description="Value of an opened input port, e.g. "
                                                                     "{'plant.in_0': 0.0}; by default the value "
                                                                     "its source has at the operating point.")


def modal_data(eig: np.ndarray, dt: float | None) -> tuple[list, list]:
    """Damping ratio and natural frequency (rad/s) of each eigenvalue (discrete ones mapped by log(z)/dt)."""
    zetas, omegas = [], []
    for lam in eig:
        s = complex(lam)
        if dt is not None:
            s = complex(np.log(s) / dt) if s != 0 else complex(-math.inf)
        wn = abs(s)
        omegas.append(rnd(wn) if math.isfinite(wn) else None)
        zetas.append(rnd(-s.real / wn) if wn > 0 and math.isfinite(wn) else None)
    return zetas, omegas


def _canonical(diagram, ref: str, direction: str) -> str:
    block = ref.rpartition(".")[0]
    port = find_input_port(diagram, ref) if direction == "in" else find_output_port(diagram, ref)
    return f"{block}.{port.name}"


def _linearize(session, spec, inputs: list[str], outputs: list[str], op: OperatingPointIn, bode: bool):
    from jaxonomy.analysis import frequency_response, linearize

    prepared = prepare(session, spec, None, check_inputs=False)
    diagram, context = prepared.diagram, prepared.context
    ins = [_canonical(diagram, r, "in") for r in inputs]
    outs = [_canonical(diagram, r, "out") for r in outputs]
    for block, value in op.states.items():
        leaf = find_system(diagram, block)
        sub = context[leaf.system_id]
        if sub.continuous_state is None:
            raise ToolError(f"block '{block}' has no continuous state; give states only for blocks with one")
        value = np.asarray(value, dtype=float)
        if value.shape != np.shape(sub.continuous_state):
            raise ToolError(f"state of '{block}' has shape {np.shape(sub.continuous_state)}, got {value.shape}")
        context = context.with_subcontext(leaf.system_id, sub.with_continuous_state(value))
    context = context.with_time(op.time)
    u0 = None
    if op.inputs:
        canonical = {_canonical(diagram, k, "in"): v for k, v in op.inputs.items()}
        unknown = set(canonical) - set(ins)
        if unknown:
            raise ToolError(f"operating_point.inputs names {sorted(unknown)}, which are not among inputs {ins}")
        u0 = canonical
    lin = linearize(diagram, context, inputs=ins, outputs=outs, u0=u0)
    png = b""
    if bode and lin.A.size + lin.D.size:
        fr = frequency_response(lin)
        names_in, names_out = lin.input_names or ins, lin.output_names or outs
        curves = [(f"{names_out[i]} / {names_in[j]}", fr.response[:, i, j])
                  for i in range(fr.response.shape[1]) for j in range(fr.response.shape[2])]
        png = bode_plot(fr.omega, curves, f"Bode: {spec.name}")
    return ins, outs, lin, png


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def linearize(
        model_id: ModelId,
        inputs: Annotated[list[str], Field(
            description="Input ports 'block.port' where the loop is opened and a perturbation u enters, e.g. "
                        "['plant.0'] (the port by name or index).")],
        outputs: Annotated[list[str], Field(description="Output ports 'block.port' measured as y, e.g. "
                                                        "['plant.out_0'].")],
        ctx: Context,
        operating_point: Annotated[OperatingPointIn | None, Field(
            description="Where to linearise: {time, states: {block: [...]}, inputs: {'block.port': value}}; "
                        "the model's initial state at t=0 when omitted.")] = None,
        bode: Annotated[bool, Field(description="Attach a Bode plot (magnitude and phase).")] = False,
    ) -> Annotated[CallToolResult, LinearizationAnswer]:
        """Linearise the model: x' = A x + B u, y = C x + D u in deviations from the operating point, with
        exact Jacobians. Answers with A, B, C, D, the eigenvalues {real, imag}, stable, and the damping ratio
        and natural frequency of each eigenvalue. Read-only: the model is not changed."""
        session = session_of(ctx)
        spec = session.model(model_id).spec
        if not inputs or not outputs:
            raise ToolError("give at least one input port and one output port, e.g. inputs=['plant.0'], "
                            "outputs=['plant.out_0']")
        ins, outs, lin, png = await heavy(ctx, _linearize, session, spec, list(inputs), list(outputs),
                                          operating_point or OperatingPointIn(), bode, what="linearization")
        eig = lin.eigenvalues()
        order = np.lexsort((eig.imag, eig.real))
        eig = eig[order]
        zetas, omegas = modal_data(eig, lin.dt)
        mat = lambda M: rnd_list(np.atleast_2d(np.asarray(M, dtype=float))) if np.size(M) else []  # noqa: E731
        result = LinearizationAnswer(
            model_id=model_id, inputs=ins, outputs=outs, A=mat(lin.A), B=mat(lin.B), C=mat(lin.C), D=mat(lin.D),
            eigenvalues=[Eigenvalue(real=rnd(e.real), imag=rnd(e.imag)) for e in eig],
            stable=bool(lin.is_stable()), damping_ratios=zetas, natural_frequencies=omegas,
        )
        return answer(result, png)
