"""Calling an FMU from compiled code: `jax.pure_callback` with clear errors.

An FMU is a native library with hidden state: it cannot be traced,
differentiated or batched. `host_call` runs a host function from inside a
traced simulation; differentiating through it raises `BlockRuntimeError`
naming the block (instead of JAX's generic message), and so does `vmap`
over one (an FMU instance cannot run several trajectories at once).
"""

from __future__ import annotations

from typing import Any, Callable

import weakref

import jax
import jax.numpy as jnp

from ..framework.errors import BlockRuntimeError

__all__ = ["host_call", "weak_method"]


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


def host_call(fn: Callable, result_shapes: Any, owner: str, *args, pure: bool = False):
    """`fn(*args)` on the host, returning arrays shaped like `result_shapes`.

    `pure=True` marks a call whose result depends on its arguments only (an
    FMU's derivatives at a given state): under `vmap` it runs once per member.
    Other calls advance the FMU and refuse `vmap`."""

    def batched_error(*_a, **_k):
        raise BlockRuntimeError(
            f"{owner}: an FMU block cannot run under jax.vmap (its FMU instance holds one trajectory's "
            "state); run the batch as a loop (simulate_batch does this for FMU blocks)")

    @jax.custom_jvp
    def call(*a):
        if pure:
            return jax.pure_callback(fn, result_shapes, *a, vmap_method="sequential")
        return _unbatchable(fn, result_shapes, batched_error, *a)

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


def _unbatchable(fn, result_shapes, batched_error, *args):
    @jax.custom_batching.custom_vmap
    def call(*a):
        return jax.pure_callback(fn, result_shapes, *a)

    @call.def_vmap
    def call_vmap(axis_size, in_batched, *a):
        batched_error()

    return call(*args)
