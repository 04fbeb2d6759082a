"""More math blocks: sign, rounding, polynomials, atan2, norms, angle wrapping, modulo.

All are direct feedthrough and stateless. Numbers are dynamic parameters,
choices (rounding function, norm order) static. Blocks whose output jumps
(Sign, Rounding, WrapToPi, Modulo) declare the jumps as zero-crossing events,
so the solver stops where the output changes level.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve
from ..framework.errors import raise_block_error as _fail
from .base import FeedthroughBlock, floating
from .nonlinear import _crossing_guard, _level_guard

__all__ = ["Sign", "Rounding", "Polynomial", "Atan2", "VectorNorm", "WrapToPi", "Modulo", "SumOfSquares"]

_IN = PortDoc("in_0", "Input u.")


@block_info(
    category="math",
    summary="Sign of the input, element-wise: -1, 0 or 1.",
    description="y = sign(u) (0 at u = 0). Each change of sign is a zero-crossing event. Its gradient is 0.",
    inputs=[_IN],
    outputs=[PortDoc("out_0", "sign(u).", shape="shape of u")],
    differentiable=False,
)
class Sign(FeedthroughBlock):
    def __init__(self, **kwargs):
        super().__init__(jnp.sign, **kwargs)
        self.declare_zero_crossing(lambda t, s, u, **p: _crossing_guard(u), name="sign")


_ROUNDING = {"floor": jnp.floor, "ceil": jnp.ceil, "round": jnp.round, "fix": jnp.trunc}


@block_info(
    category="math",
    summary="Rounds the input to an integer value, element-wise (floor, ceil, round or fix).",
    description=(
        "floor rounds towards -inf, ceil towards +inf, round to the nearest integer (halves to even, like "
        "numpy.round), fix towards zero. Each change of level is an event. Its gradient is 0."
    ),
    parameters={"function": ParamDoc("The rounding function.", choices=tuple(_ROUNDING))},
    inputs=[_IN],
    outputs=[PortDoc("out_0", "function(u), as floats.", shape="shape of u")],
    differentiable=False,
    example="Rounding('floor')",
)
class Rounding(FeedthroughBlock):
    def __init__(self, function="round", **kwargs):
        fn = _ROUNDING.get(function) if isinstance(function, str) else None
        super().__init__(lambda u: (fn or jnp.round)(floating(u)), **kwargs)
        if fn is None:
            _fail(self, f"function={function!r} is not one of {list(_ROUNDING)}")
        self.declare_static_parameter("function", function)
        self.declare_zero_crossing(lambda t, s, u, **p: _level_guard(fn(jnp.asarray(u, float))),
                                   direction="edge_detection", name="level")


@block_info(
    category="math",
    summary="Evaluates a polynomial of the input, element-wise (highest power first, like numpy.polyval).",
    description=(
        "y = c[0] u^(n-1) + c[1] u^(n-2) + ... + c[n-1] for coefficients c of length n, evaluated by "
        "Horner's rule. The coefficients are one dynamic parameter (differentiable, batchable)."
    ),
    parameters={"coefficients": "Coefficients, highest power first (a non-empty 1-D array)."},
    inputs=[_IN],
    outputs=[PortDoc("out_0", "p(u).", shape="shape of u")],
    example="Polynomial([1.0, 0.0, -2.0])",
    example_args={"coefficients": [1.0, 0.0, -2.0]},
)
class Polynomial(FeedthroughBlock):
    def __init__(self, coefficients, **kwargs):
        super().__init__(lambda u, coefficients: jnp.polyval(coefficients, u),
                         parameters={"coefficients": coefficients}, **kwargs)
        shape = np.shape(resolve(coefficients))
        if len(shape) != 1 or shape[0] == 0:
            _fail(self, f"coefficients={coefficients!r} must be a non-empty 1-D array (highest power first)")


@block_info(
    category="math",
    summary="Four-quadrant arctangent: y = atan2(y_in, x_in), in (-pi, pi].",
    description=(
        "The angle of the point (x, y), element-wise, as numpy.arctan2. The output jumps by 2 pi where the "
        "point crosses the negative x axis; the solver is stopped there by an event on y while x < 0 (which "
        "may also stop, harmlessly, when x changes sign)."
    ),
    inputs=[PortDoc("y", "Ordinate y."), PortDoc("x", "Abscissa x.")],
    outputs=[PortDoc("out_0", "atan2(y, x), rad.")],
    example="Atan2()",
)
class Atan2(LeafSystem):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port("y")
        self.declare_input_port("x")
        self.declare_output_port(lambda t, s, y, x, **p: jnp.arctan2(y, x), requires_inputs=True)
        self.declare_zero_crossing(
            lambda t, s, y, x, **p: _crossing_guard(jnp.where(jnp.asarray(x) < 0, jnp.asarray(y, float), 1.0)),
            name="branch_cut")


_ORDS = (1, 2, "inf")


@block_info(
    category="math",
    summary="Norm of a vector input: 1-, 2- (Euclidean) or infinity-norm.",
    description=(
        "y = ||u||_ord over all elements of u (flattened), as numpy.linalg.norm. The 2-norm's gradient "
        "u / ||u|| is undefined at u = 0."
    ),
    parameters={"ord": ParamDoc("Order of the norm.", choices=_ORDS, type="any")},
    inputs=[PortDoc("in_0", "Vector u.", shape="(n,)")],
    outputs=[PortDoc("out_0", "||u||.", shape="scalar")],
    example="VectorNorm(ord=2)",
)
class VectorNorm(FeedthroughBlock):
    def __init__(self, ord=2, **kwargs):
        key = "inf" if (isinstance(ord, float) and np.isinf(ord)) else ord
        order = {1: 1, 2: 2, "inf": jnp.inf}.get(key) if not isinstance(key, bool) else None
        super().__init__(lambda u: jnp.linalg.norm(jnp.ravel(u), ord=order or 2), **kwargs)
        if order is None:
            _fail(self, f"ord={ord!r} is not one of {list(_ORDS)}")
        self.declare_static_parameter("ord", key)


@block_info(
    category="math",
    summary="Wraps an angle into [-pi, pi).",
    description=(
        "y = mod(u + pi, 2 pi) - pi, element-wise. The output jumps by 2 pi where u crosses pi + 2 k pi; "
        "those crossings are events. The gradient is 1 away from them."
    ),
    inputs=[PortDoc("in_0", "Angle u, rad.")],
    outputs=[PortDoc("out_0", "Wrapped angle in [-pi, pi), rad.", shape="shape of u")],
)
class WrapToPi(FeedthroughBlock):
    def __init__(self, **kwargs):
        super().__init__(lambda u: jnp.mod(floating(u) + jnp.pi, 2 * jnp.pi) - jnp.pi, **kwargs)
        self.declare_zero_crossing(
            lambda t, s, u, **p: _level_guard(jnp.floor((jnp.asarray(u, float) + jnp.pi) / (2 * jnp.pi))),
            direction="edge_detection", name="wrap")


@block_info(
    category="math",
    summary="Remainder of the input divided by a divisor, with the sign of the divisor (numpy.mod).",
    description=(
        "y = u - divisor floor(u / divisor), element-wise. The output jumps where u crosses a multiple of "
        "the divisor; those crossings are events. divisor is dynamic; dy/du = 1 between the jumps."
    ),
    parameters={"divisor": "Divisor (non-zero; a scalar or an array that broadcasts with u)."},
    inputs=[_IN],
    outputs=[PortDoc("out_0", "mod(u, divisor).")],
    example="Modulo(2.0)",
    example_args={"divisor": 2.0},
)
class Modulo(FeedthroughBlock):
    def __init__(self, divisor, **kwargs):
        super().__init__(lambda u, divisor: jnp.mod(u, divisor), parameters={"divisor": divisor}, **kwargs)
        value = resolve(divisor)
        if np.any(np.asarray(value, dtype=float) == 0):
            _fail(self, f"divisor={divisor!r} must be non-zero")
        self.declare_zero_crossing(
            lambda t, s, u, divisor: _level_guard(jnp.floor(jnp.asarray(u, float) / divisor)),
            direction="edge_detection", name="wrap")


@block_info(
    category="math",
    summary="Sum of the squares of all elements of the input: y = sum(u^2).",
    inputs=[_IN],
    outputs=[PortDoc("out_0", "sum(u ** 2).", shape="scalar")],
)
class SumOfSquares(FeedthroughBlock):
    def __init__(self, **kwargs):
        super().__init__(lambda u: jnp.sum(jnp.square(u)), **kwargs)
