"""Compile memory is estimated before XLA compiles a simulation program, and refused above the limit.

`mcp_server/budgets.py` traces the whole program (`jax.make_jaxpr`, nothing compiled) once per
structure, solver and recorded ports, and estimates `MB_PER_EQUATION` per equation. In-process and
small: the refused model is only traced, never compiled.
"""

from __future__ import annotations

import math
import random

import anyio
import pytest
from mcp import Client

from mcp_server import budgets
from mcp_server.budgets import MB_PER_EQUATION, compile_budget_mb, program_size
from mcp_server.errors import ToolError
from mcp_server.limits import Limits
from mcp_server.operations import model_for, options_for, simulate_op
from mcp_server.server import build_server


def _chain(name: str, n: int) -> dict:
    """Sine -> (Gain 0.9 -> Integrator) x n."""
    blocks = [{"type": "Sine", "name": "s", "parameters": {}}]
    connections, source = [], "s.out_0"
    for i in range(n):
        blocks += [{"type": "Gain", "name": f"g{i}", "parameters": {"gain": 0.9}},
                   {"type": "Integrator", "name": f"i{i}", "parameters": {"initial_state": 0.0}}]
        connections += [{"source": source, "target": f"g{i}.in_0"}, {"source": f"g{i}.out_0", "target": f"i{i}.in_0"}]
        source = f"i{i}.out_0"
    return {"name": name, "blocks": blocks, "connections": connections, "stop_time": 1.0}


def _formulas(name: str, states: int, terms: int) -> dict:
    """One ExpressionODE of `states` states, each derivative a sum of `terms` products (legal: < 400 parts)."""
    rnd = random.Random(0)
    names = [f"x{i}" for i in range(states)]
    equations = ["+".join(f"{rnd.uniform(-1, 1):.3f}*{rnd.choice(names)}" for _ in range(terms)) for _ in names]
    return {"name": name, "blocks": [{"type": "ExpressionODE", "name": "o",
                                      "parameters": {"states": names, "equations": equations}}],
            "connections": [], "stop_time": 1.0}


@pytest.fixture
def default_budget():
    token = compile_budget_mb.set(Limits().max_compile_memory_mb)
    yield Limits().max_compile_memory_mb
    compile_budget_mb.reset(token)


def test_a_legal_model_compiles_and_warm_runs_do_not_trace_again(default_budget, monkeypatch):
    spec = _chain("compile-ok", 2)
    first = simulate_op(spec, {"stop_time": 1.0, "signals": ["i0.out_0"]})
    # i0 integrates 0.9 sin t from 0: 0.9 (1 - cos t)
    assert first["outputs"]["i0.out_0"][-1] == pytest.approx(0.9 * (1.0 - math.cos(1.0)), rel=1e-5)
    model, context, parsed, _ = model_for(spec)
    ports = model.ports(model.signal_names())  # every output is recorded (fewer than max_signals)
    size = program_size(model, context, ports, options_for(parsed, {}, 1.0))
    assert 100 < size and size * MB_PER_EQUATION < default_budget

    def traced_again(*args, **kwargs):
        raise AssertionError("a warm run traced the program again")

    monkeypatch.setattr(budgets, "_equations", traced_again)
    warm = simulate_op(spec, {"stop_time": 1.0, "signals": ["i0.out_0"]})
    assert not warm["recompiled"] and warm["structure_cached"]


def test_a_program_over_the_limit_is_refused_before_it_is_compiled(default_budget):
    spec = _formulas("compile-big", 40, 60)  # legal formulas, 39,275 equations in the program
    with pytest.raises(ToolError) as info:
        simulate_op(spec, {"stop_time": 1.0})
    text = str(info.value)
    assert "operations; compiling it needs about" in text, text
    assert f"over the server's compile limit of {default_budget:,.0f} MB (max_compile_memory_mb" in text, text
    assert "Use fewer states or shorter formulas, fewer or smaller blocks" in text, text
    model = model_for(spec)[0]
    assert model.compile_count() == 0  # traced, never compiled
    with pytest.raises(ToolError, match="compile limit"):  # the count is kept: refused again without tracing
        simulate_op(spec, {"stop_time": 2.0})


def test_without_a_budget_nothing_is_traced(monkeypatch):
    # Plain Python use of the operations (no server): no compile budget, no extra trace.
    monkeypatch.setattr(budgets, "program_size", lambda *a: (_ for _ in ()).throw(AssertionError("traced")))
    out = simulate_op(_chain("compile-plain", 1), {"stop_time": 1.0, "signals": ["i0.out_0"]})
    assert out["outputs"]["i0.out_0"][-1] == pytest.approx(0.9 * (1.0 - math.cos(1.0)), rel=1e-5)


def test_the_server_applies_its_configured_compile_limit():
    async def steps():
        async with Client(build_server(Limits(max_compile_memory_mb=20.0, max_wall_time_s=60.0))) as client:
            mid = (await client.call_tool("import_model", {"spec": _chain("compile-server", 2)})
                   ).structured_content["model_id"]
            answer = await client.call_tool("simulate", {"model_id": mid, "plot": False})
            models = await client.call_tool("list_models", {})
            return answer, models

    answer, models = anyio.run(steps)
    assert answer.is_error
    assert "over the server's compile limit of 20 MB" in answer.content[0].text, answer.content[0].text
    assert not models.is_error
