"""Shared helpers of the acausal tests: compile, simulate, read sensor outputs."""

from __future__ import annotations

import numpy as np

import jaxonomy as jx
from jaxonomy.acausal import AcausalCompiler


def series_loop(ad, source, elements, ground, sensor=None, across=None):
    """Connect `source` ('p' -> 'n') through `elements` in series back to itself, ground its 'n' pin,
    and put `sensor` (if given) across `across` (default: the last element), its 'n' pin on ground."""
    previous, pin = source, "p"
    for element in elements:
        ad.connect(previous, pin, element, "p")
        previous, pin = element, "n"
    ad.connect(previous, pin, source, "n")
    ad.connect(source, "n", ground, "p")
    if sensor is not None:
        ad.connect(sensor, "p", across if across is not None else elements[-1], "p")
        ad.connect(sensor, "n", ground, "p")


def compile_block(ev, ad, name="plant"):
    return AcausalCompiler(ev, ad)(name=name)


def run(block, t_end, outputs, rtol=1e-11, atol=1e-12, method="auto", context=None, t_eval=None):
    """Simulate a lone block; return (time, {output name: values})."""
    builder = jx.DiagramBuilder()
    b = builder.add(block)
    diagram = builder.build()
    ctx = context if context is not None else diagram.create_context()
    signals = {n: b.get_output_port(n) for n in outputs}
    opts = jx.SimulatorOptions(rtol=rtol, atol=atol, ode_solver_method=method, max_major_step_length=t_end / 50)
    res = jx.simulate(diagram, ctx, (0.0, t_end), recorded_signals=signals, options=opts)
    return np.asarray(res.time), {n: np.asarray(res.outputs[n]) for n in outputs}
