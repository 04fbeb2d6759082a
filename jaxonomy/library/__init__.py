"""The block library. Every public block is re-exported here; `catalog()` lists them.

Each family lives in its own module; this file only gathers their `__all__`.
"""

from __future__ import annotations

from . import (  # each family module; their names are gathered in this order (a later one wins)
    base, sources, random, math_ops, logic, routing, integrators, discrete, delay, nonlinear, tables,
    containers, data_source, rotations, physics, custom, custom_python, state_machine, expression, linear_system, pid, lqr,
    state_estimators, mpc, nmpc, plants, math_extra, cost, neural, acausal_model, fmu_import, reference_subdiagram,
)

_MODULES = (
    base, sources, random, math_ops, logic, routing, integrators, discrete, delay, nonlinear, tables,
    containers, data_source, rotations, physics, custom, custom_python, state_machine, expression, linear_system, pid, lqr,
    state_estimators, mpc, nmpc, plants, math_extra, cost, neural, acausal_model, fmu_import, reference_subdiagram,
)

__all__: list[str] = []
for _module in _MODULES:
    for _attr in _module.__all__:
        globals()[_attr] = getattr(_module, _attr)
        __all__.append(_attr)

from .catalog import catalog, categories, get_block  # noqa: E402

__all__ += ["catalog", "categories", "get_block"]
del _module, _attr
