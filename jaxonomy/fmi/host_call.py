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
        raise BlockRuntimeError(
            f"{owner}: an FMU block is not differentiable (it runs native code through a host callback); "
            "take gradients with respect to parameters that do not pass through the FMU, or use finite "
            "differences")

    return call(*args)


def _unbatchable(fn, result_shapes, batched_error, *args):
    @jax.custom_batching.custom_vmap
    def call(*a):
        return jax.pure_callback(fn, result_shapes, *a)

    @call.def_vmap
    def call_vmap(axis_size, in_batched, *a):
        batched_error()

    return call(*args)
