"""Generic block shapes that most library blocks are made from."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..framework.errors import raise_block_error
from ..framework.leaf_system import LeafSystem
from ..framework.parameters import resolve
from ..simulation.time_scales import unknown_time_scale

__all__ = ["FeedthroughBlock", "SourceBlock", "ReduceBlock"]


def floating(x: Any) -> Any:
    """`x` as a floating-point array for a block's arithmetic: a float or complex signal keeps its
    dtype (a float32 signal stays float32, as in Jaxonomy 3.1), integers and booleans become the
    default float."""
    import jax.numpy as jnp

    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.inexact) else x.astype(float)


def float_parameter(value: Any) -> Any:
    """A numeric block parameter as a float without fixing its precision: a Python number stays a
    Python float (weakly typed when declared: it follows the signal's dtype), an array or list
    becomes a float64 array."""
    value = resolve(value)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return np.asarray(value, dtype=float)


def count_argument(block: LeafSystem, name: str, value: Any, minimum: int = 1) -> int:
    """`value` as an int >= `minimum`, or a ParameterError naming block and argument."""
    value = resolve(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise_block_error(block, f"{name}={value!r} must be an integer >= {minimum}")
    return int(value)


class FeedthroughBlock(LeafSystem):
    """One input, one output: `y = func(u, **params)` (direct feedthrough)."""

    def __init__(self, func: Callable, parameters: dict[str, Any] | None = None, **kwargs):
        super().__init__(**kwargs)
        for name, value in (parameters or {}).items():
            self.declare_dynamic_parameter(name, value)
        self.declare_input_port()
        self._func = func
        self.declare_output_port(lambda time, state, u, **params: func(u, **params), requires_inputs=True)


class SourceBlock(LeafSystem):
    """No input, one output: `y = func(t, **params)`.

    `time_scale` is the shortest time over which func goes up and down again
    (a period): a guard fed by this source is probed at least 32 times per
    time_scale, so a step of the solver never jumps over two of its crossings
    (`jaxonomy.simulation.time_scales`). When None, the guards are probed 1000
    times over the run.
    """

    def __init__(self, func: Callable, parameters: dict[str, Any] | None = None, *,
                 time_scale: float | None = None, **kwargs):
        super().__init__(**kwargs)
        for name, value in (parameters or {}).items():
            self.declare_dynamic_parameter(name, value)
        if time_scale is not None and not float(time_scale) > 0:
            raise_block_error(self, f"time_scale={time_scale!r} must be a positive time (or None: unknown)")
        self._func = func
        self._time_scale = None if time_scale is None else float(time_scale)
        self.declare_output_port(lambda time, state, **params: func(time, **params), requires_inputs=False)

    def signal_time_scale(self, t0, tf, **params):
        """The time scale the loop caps its steps by when this source feeds a guard."""
        return unknown_time_scale(t0, tf) if self._time_scale is None else self._time_scale


class ReduceBlock(LeafSystem):
    """`n_in` inputs, one output: `y = op(tuple_of_inputs, **params)`."""

    def __init__(self, n_in: int, op: Callable, parameters: dict[str, Any] | None = None, **kwargs):
        super().__init__(**kwargs)
        for name, value in (parameters or {}).items():
            self.declare_dynamic_parameter(name, value)
        for _ in range(int(n_in)):
            self.declare_input_port()
        self._op = op
        self.declare_output_port(lambda time, state, *inputs, **params: op(inputs, **params), requires_inputs=True)
