"""Calling an FMU from compiled code: a host callback with clear errors.

An FMU is a native library with hidden state: it cannot be traced,
differentiated or batched. `host_call` runs a host function from inside a
traced simulation. Differentiating through a call that advances the FMU
raises `BlockRuntimeError` naming the block (instead of JAX's generic
message), and so does `vmap` over one (an FMU instance cannot run several
trajectories at once). Calls that are pure functions of their arguments (an
FMU's derivatives at a given state) get central-difference derivatives, so
the event search can ask which way a guard moves.

The call is a small primitive lowered with JAX's own Python-callback
emitter, which hands the host function NumPy views of the operands.
`jax.pure_callback` first copies every operand into a new device array (on
a 2-core host some 40-50 us each, about 0.8 ms per call with a few
operands under load): too slow for one call per communication step.
Where that emitter is not available, `jax.pure_callback` is used.
"""

from __future__ import annotations


import weakref
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import BlockRuntimeError

__all__ = ["host_call", "weak_method"]

try:  # JAX's callback emitter (internal; present in jax 0.4.30 - 0.10)
    from jax._src.callback import emit_python_callback as _emit
    from jax.extend.core import Primitive
    from jax.interpreters import batching, mlir
except ImportError:  # pragma: no cover - depends on the JAX version
    _emit = None


def weak_method(method: Callable) -> Callable:
    """`method` through a weak reference to its object. Compiled programs keep their
    callbacks alive; a strong reference would keep the block, and its FMU
    instance, alive as long as the program stays in JAX's caches."""
    ref = weakref.WeakMethod(method)

    def call(*args):
        bound = ref()
        if bound is None:
            raise BlockRuntimeError("an FMU block was garbage-collected while a compiled program still used it")
        return bound(*args)

    return call


class _Flat:
    """A host function on flat NumPy operands; hashable by identity (a primitive parameter)."""

    def __init__(self, fn: Callable, in_tree, out_tree, out_avals: tuple, batched_error: Callable | None):
        self.fn, self.in_tree, self.out_tree, self.out_avals = fn, in_tree, out_tree, out_avals
        self.batched_error = batched_error

    def __call__(self, *flat):
        args = jax.tree_util.tree_unflatten(self.in_tree, flat)
        out = jax.tree_util.tree_leaves(self.fn(*args))
        return tuple(np.asarray(o, dtype=a.dtype).reshape(a.shape) for o, a in zip(out, self.out_avals))


if _emit is not None:
    _host_p = Primitive("fmu_host_call")
    _host_p.multiple_results = True

    def _abstract(*avals, flat: _Flat):
        return [jax.core.ShapedArray(a.shape, a.dtype) for a in flat.out_avals]

    def _impl(*args, flat: _Flat):
        return [jnp.asarray(o) for o in flat(*(np.asarray(a) for a in args))]

    def _lower(ctx, *args, flat: _Flat):
        result, _, _ = _emit(ctx, flat, None, list(args), ctx.avals_in, ctx.avals_out, has_side_effect=False,
                             returns_token=False)
        return result

    def _batch(args, dims, *, flat: _Flat):
        if flat.batched_error is not None:
            flat.batched_error()
        size = next(a.shape[d] for a, d in zip(args, dims) if d is not None)
        moved = [jnp.moveaxis(a, d, 0) if d is not None else jnp.broadcast_to(a, (size,) + a.shape)
                 for a, d in zip(args, dims)]
        out = jax.lax.map(lambda xs: _host_p.bind(*xs, flat=flat), moved)
        return list(out), [0] * len(out)

    _host_p.def_abstract_eval(_abstract)
    _host_p.def_impl(_impl)
    mlir.register_lowering(_host_p, _lower, cacheable=False)
    batching.primitive_batchers[_host_p] = _batch


def _raw_call(fn: Callable, result_shapes: Any, batched_error: Callable | None, *args):
    flat_args, in_tree = jax.tree_util.tree_flatten(args)
    out_leaves, out_tree = jax.tree_util.tree_flatten(result_shapes)
    if _emit is None:  # pragma: no cover
        if batched_error is None:
            return jax.pure_callback(fn, result_shapes, *args, vmap_method="sequential")
        return jax.pure_callback(fn, result_shapes, *args)
    flat = _Flat(fn, in_tree, out_tree, tuple(out_leaves), batched_error)
    out = _host_p.bind(*(jnp.asarray(a) for a in flat_args), flat=flat)
    return jax.tree_util.tree_unflatten(out_tree, out)


def host_call(fn: Callable, result_shapes: Any, owner: str, *args, pure: bool = False):
    """`fn(*args)` on the host (NumPy arguments), returning arrays shaped like
    `result_shapes` (a pytree of `jax.ShapeDtypeStruct`).

    `pure=True` marks a call whose result depends on its arguments only: under
    `vmap` it runs once per member, and its derivative is a central
    difference. Other calls advance the FMU and refuse `vmap` and autodiff."""

    def batched_error(*_a, **_k):
        raise BlockRuntimeError(
            f"{owner}: an FMU block cannot run under jax.vmap (its FMU instance holds one trajectory's "
            "state); run the batch as a loop")

    @jax.custom_jvp
    def call(*a):
        return _raw_call(fn, result_shapes, None if pure else batched_error, *a)

    @call.defjvp
    def call_jvp(primals, tangents):
        if pure:
            return call(*primals), _central_difference(call, primals, tangents)
        raise BlockRuntimeError(
            f"{owner}: an FMU block is not differentiable (it runs native code through a host callback); "
            "take gradients with respect to parameters that do not pass through the FMU, or use finite "
            "differences")

    return call(*args)


def _central_difference(f: Callable, primals, tangents):
    """The directional derivative of `f` along the tangents of its float arguments,
    by a central difference (for the event search's uses: the direction a guard moves
    in, an event time's sensitivity; about 1e-7 relative accuracy)."""
    leaves, tree = jax.tree_util.tree_flatten(primals)
    t_leaves = jax.tree_util.tree_leaves(tangents, is_leaf=lambda x: x is None)
    floats = [jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) for a in leaves]
    norm = sum((jnp.sum(jnp.abs(jnp.asarray(a, jnp.float64))) for a, fl in zip(leaves, floats) if fl), 0.0)
    tnorm = sum((jnp.sum(jnp.abs(jnp.asarray(d, jnp.float64))) for d, fl in zip(t_leaves, floats) if fl), 0.0)
    eps = 1e-7 * (1.0 + norm) / jnp.where(tnorm > 0, tnorm, 1.0)

    def shifted(sign):
        moved = [a + (sign * eps * d).astype(jnp.asarray(a).dtype) if fl else a
                 for a, d, fl in zip(leaves, t_leaves, floats)]
        return f(*jax.tree_util.tree_unflatten(tree, moved))

    plus, minus = shifted(1.0), shifted(-1.0)
    return jax.tree_util.tree_map(
        lambda p, m: ((p - m) / (2 * eps)).astype(p.dtype) if jnp.issubdtype(p.dtype, jnp.floating)
        else jnp.zeros(p.shape, jax.dtypes.float0), plus, minus)



