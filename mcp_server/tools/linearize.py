"""linearize: A, B, C, D at an operating point, with poles, damping and an optional Bode plot."""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from mcp.server.mcpserver import Context, MCPServer
from mcp.types import CallToolResult
from pydantic import BaseModel, ConfigDict, Field

from .. import operations
from ..plots import bode_plot
from ..schemas import Eigenvalue, LinearizationAnswer
from ..summaries import rnd, rnd_list
from ._common import READ_ONLY, ToolError, answer, heavy, session_of, spec_data
from .models import ModelId

__all__ = ["register", "OperatingPointIn", "modal_data"]


class OperatingPointIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    time: float = Field(0.0, description="For time-varying blocks.")
    states: dict[str, Any] = Field(default_factory=dict, description="Continuous state per block, e.g. "
                                                                     "{'pendulum': [3.14159, 0.0]}.")
    inputs: dict[str, Any] = Field(default_factory=dict, description="Opened input values, e.g. {'plant.in_0': "
                                                                     "0.0}; default: what its source gives.")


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


def _linearize(spec: dict, request: dict):
    """linearize_op and, when asked, the Bode plot (a thread: the plot is drawn beside the answer)."""
    out = operations.linearize_op(spec, request)
    png = b""
    if "omega" in out:
        names_in, names_out = out["input_names"], out["output_names"]
        fr = out["response"]
        curves = [(f"{names_out[i]} / {names_in[j]}", fr[:, i, j]) for i in range(fr.shape[1])
                  for j in range(fr.shape[2])]
        png = bode_plot(out["omega"], curves, f"Bode: {spec['name']}")
    return out, png


def register(server: MCPServer) -> None:
    @server.tool(annotations=READ_ONLY)
    async def linearize(
        model_id: ModelId,
        inputs: Annotated[list[str], Field(
            description="Input ports opened for u, e.g. ['plant.in_0'].")],
        outputs: Annotated[list[str], Field(description="Signals measured as y, e.g. ['plant.out_0'].")],
        ctx: Context,
        operating_point: Annotated[OperatingPointIn | None, Field(
            description="Default: the initial state at t=0.")] = None,
        bode: Annotated[bool, Field(description="Attach a Bode plot.")] = False,
    ) -> Annotated[CallToolResult, LinearizationAnswer]:
        """x' = A x + B u, y = C x + D u in deviations from the operating point (exact Jacobians). Answers
        with A, B, C, D, eigenvalues {real, imag}, stable, damping_ratios, natural_frequencies. The model is
        not changed."""
        session = session_of(ctx)
        spec = session.model(model_id).spec
        if not inputs or not outputs:
            raise ToolError("give at least one input port and one output port, e.g. inputs=['plant.0'], "
                            "outputs=['plant.out_0']")
        op = operating_point or OperatingPointIn()
        request = {"inputs": list(inputs), "outputs": list(outputs), "states": op.states, "input_values": op.inputs,
                   "time": op.time, "bode": bode}
        if bode:
            out, png = await heavy(ctx, _linearize, spec_data(spec), request, what="linearization")
        else:
            out, png = await heavy(ctx, operations.linearize_op, spec_data(spec), request,
                                   what="linearization"), b""
        ins, outs = out["inputs"], out["outputs"]
        eig = out["eigenvalues"]
        order = np.lexsort((eig.imag, eig.real))
        eig = eig[order]
        zetas, omegas = modal_data(eig, out["dt"])
        mat = lambda M: rnd_list(np.atleast_2d(np.asarray(M, dtype=float))) if np.size(M) else []  # noqa: E731
        result = LinearizationAnswer(
            model_id=model_id, inputs=ins, outputs=outs, A=mat(out["A"]), B=mat(out["B"]), C=mat(out["C"]),
            D=mat(out["D"]),
            eigenvalues=[Eigenvalue(real=rnd(e.real), imag=rnd(e.imag)) for e in eig],
            stable=out["stable"], damping_ratios=zetas, natural_frequencies=omegas,
        )
        return answer(result, png)
