"""Pure functions extracted from systems, for use inside `jit`, `grad` and `vmap`."""

from __future__ import annotations

from typing import Any, Callable, Sequence

from .errors import BuildError
from .leaf_system import LeafSystem
from .plan import context_arrays, get_plan

__all__ = ["submodel_function"]


def submodel_function(system, output_ports: Sequence | None = None, input_ports: Sequence | None = None,
                      auto_seed: bool = True) -> Callable[..., Any]:
    """`f(context, *inputs) -> outputs`: the system's outputs as a pure function.

    `inputs` feed the system's own (root) input ports in order; `output_ports`
    default to the system's output ports. The result is a tuple, or a single
    value when one port is asked for. The function can be jitted, differentiated
    and vmapped.

    Raises `ValueError` when there are no output ports to compute, and the
    function raises `TypeError` ("expected N input(s)") when called with more
    inputs than the system has, or fewer while a missing one has no fixed value.
    """
    plan = get_plan(system)
    ports = list(system.output_ports if output_ports is None else output_ports)
    if not ports:
        raise ValueError(f"submodel_function: '{system.name}' has no output ports to compute; pass output_ports=[...] "
                         "or export an output")
    located = []
    for port in ports:
        inner = port
        while not isinstance(inner.system, LeafSystem):
            inner = inner.inner
        if inner.system.system_id not in plan.index:
            raise BuildError(f"submodel_function: port '{port.name}' of '{port.system.name}' is not in '{system.name}'")
        located.append((plan.index[inner.system.system_id], inner.index))
    if input_ports is not None and list(input_ports) != list(system.input_ports)[: len(input_ports)]:
        raise BuildError("submodel_function: input_ports must be the system's own input ports, in order")

    n_inputs = len(system.input_ports)

    def f(context, *inputs):
        if len(inputs) > n_inputs or any(v is None for v in plan.fixed_external_inputs()[len(inputs):]):
            missing = [p.name for k, p in enumerate(system.input_ports)
                       if k >= len(inputs) and plan.fixed_external_inputs()[k] is None]
            raise TypeError(f"submodel_function of '{system.name}': expected {n_inputs} input(s), got {len(inputs)}"
                            + (f"; pass values for {missing} (or fix_value them)" if missing else ""))
        t, states, params = context_arrays(plan, context)
        fixed = plan.fixed_external_inputs()
        ext = tuple(inputs) + tuple(fixed[len(inputs):])
        values = plan.outputs(t, states, params, ext, located)
        return values[0] if len(values) == 1 else tuple(values)

    return f
