"""Cost blocks: the running quadratic cost of a state and an input, and its integral.

Q and R are dynamic parameters, so a cost can be re-weighted, batched over
and differentiated without recompiling.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve

__all__ = ["QuadraticCost", "IntegratedQuadraticCost", "quadratic_cost"]


def quadratic_cost(x: Any, u: Any, Q: Any, R: Any) -> jnp.ndarray:
    """`x' Q x + u' R u` for vectors x, u (flattened) and square Q, R; a scalar Q or R weighs `|x|^2` or `|u|^2`."""
    return _quadratic_form(x, Q) + _quadratic_form(u, R)


def _quadratic_form(v: Any, M: Any) -> jnp.ndarray:
    v = jnp.ravel(jnp.asarray(v, float))
    M = jnp.asarray(M, float)
    if M.ndim == 0:
        return M * jnp.dot(v, v)
    return v @ M @ v


def _check_weight(block: LeafSystem, name: str, value: Any) -> None:
    shape = np.shape(resolve(value))
    if not (len(shape) == 0 or (len(shape) == 2 and shape[0] == shape[1])):
        raise ParameterError(f"{type(block).__name__} '{block.name}': {name} has shape {shape}; "
                             "give a square matrix (n, n) or a scalar weight")


class _QuadraticCostBase(LeafSystem):
    def _declare_weights(self, Q: Any, R: Any) -> None:
        _check_weight(self, "Q", Q)
        _check_weight(self, "R", R)
        self.declare_dynamic_parameter("Q", Q)
        self.declare_dynamic_parameter("R", R)
        self.declare_input_port("x")
        self.declare_input_port("u")


_WEIGHTS = {
    "Q": ParamDoc("State weight: a symmetric (n, n) matrix, or a scalar q for q |x|^2.",
                  unit="cost / (unit of x)^2", type="array"),
    "R": ParamDoc("Input weight: a symmetric (m, m) matrix, or a scalar r for r |u|^2.",
                  unit="cost / (unit of u)^2", type="array"),
}
_PORTS = [PortDoc("x", "State x (flattened to a vector of size n).", shape="(n,)"),
          PortDoc("u", "Input u (flattened to a vector of size m).", shape="(m,)")]


@block_info(
    category="control",
    summary="Running quadratic cost: y = x' Q x + u' R u.",
    description=(
        "The instantaneous LQR-type cost of a state x and an input u (direct feedthrough from both). Q and R "
        "are dynamic; a scalar weight multiplies the squared norm. Integrate it (or use "
        "IntegratedQuadraticCost) for the cost of a trajectory."
    ),
    parameters=dict(_WEIGHTS),
    inputs=_PORTS,
    outputs=[PortDoc("out_0", "x' Q x + u' R u.", shape="scalar")],
    example="QuadraticCost(Q=[[1.0, 0.0], [0.0, 1.0]], R=[[0.1]])",
    example_args={"Q": [[1.0, 0.0], [0.0, 2.0]], "R": [[0.5]]},
)
class QuadraticCost(_QuadraticCostBase):
    def __init__(self, Q, R, **kwargs):
        super().__init__(**kwargs)
        self._declare_weights(Q, R)
        self.declare_output_port(lambda t, s, x, u, Q, R: quadratic_cost(x, u, Q, R), requires_inputs=True)


@block_info(
    category="control",
    summary="Integrated quadratic cost: J' = x' Q x + u' R u, output J.",
    description=(
        "A continuous state J(t) = J(0) + integral of (x' Q x + u' R u) dt, the LQR cost of the trajectory "
        "so far. The output reads the state only (no feedthrough), so it may close a loop. Q and R are dynamic."
    ),
    parameters={**_WEIGHTS, "initial_state": "J(0)."},
    inputs=_PORTS,
    outputs=[PortDoc("out_0", "Accumulated cost J.", shape="scalar")],
    example="IntegratedQuadraticCost(Q=[[1.0, 0.0], [0.0, 1.0]], R=[[0.1]])",
    example_args={"Q": [[1.0, 0.0], [0.0, 2.0]], "R": [[0.5]]},
)
class IntegratedQuadraticCost(_QuadraticCostBase):
    def __init__(self, Q, R, initial_state=0.0, **kwargs):
        super().__init__(**kwargs)
        self._declare_weights(Q, R)
        self.declare_continuous_state(default_value=jnp.asarray(initial_state, float), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, time, state, x, u, Q, R):
        return quadratic_cost(x, u, Q, R)
