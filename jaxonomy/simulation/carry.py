"""The hybrid loop's carry, and how it travels packed through XLA's loops.

`Carry` holds everything one iteration reads and writes. `CarryPack` packs it
into one flat array per dtype for the host and forward loops (XLA's CPU
runtime pays per kernel, and gives every scalar of a loop carry one of its
own); `IntegerPack` packs only the integer leaves for the reverse-mode loop,
whose float leaves equinox must see one by one. docs/architecture.md has the
measurements behind both.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Carry", "CarryPack", "IntegerPack", "Status", "packed_while"]


class Status:
    RUNNING = 0
    DONE = 1
    TERMINAL = 2
    MAX_STEPS = 3
    MAX_MAJOR = 4
    NONFINITE = 5
    STEP_TOO_SMALL = 6
    ZENO = 7
    BUFFER_FULL = 8


class Carry(NamedTuple):
    t: jax.Array
    xc: jax.Array
    rest: tuple  # leaf states with continuous_state removed
    aux: Any  # solver state (e.g. FSAL derivative)
    h: jax.Array
    ticks: jax.Array  # next tick of each rate group (int64)
    den: jax.Array  # denominator of the tick time base (traced on purpose)
    w0: jax.Array  # guard values at (t, x)
    status: jax.Array
    n_iter: jax.Array
    n_accepted: jax.Array
    n_rejected: jax.Array
    n_major: jax.Array
    event_counts: jax.Array
    zeno_count: jax.Array
    t_last_event: jax.Array
    buf_t: jax.Array
    buf_y: tuple
    idx: jax.Array
    pend_t: jax.Array  # the stage: rows not yet copied to the buffers (`HybridLoop.flush`)
    pend_y: tuple
    pend_n: jax.Array  # rows in the stage
    iter_stop: jax.Array  # a host chunk ends here, so long runs return to the host now and then
    # Phased loops (`HybridLoop.phased`): an accepted step whose guards crossed leaves the
    # carry at its start and records the attempt here; the outer loop then locates and
    # applies the event. None in the other loops.
    ev_pending: Any = None  # int64: 1 while an event waits
    ev_h: Any = None  # the attempted step size
    ev_dense: Any = None  # the attempt's dense output
    ev_w: Any = None  # guard values at the step start, its probes and its end
    # The event log (`event_log.py`), with `record_event_times=True` only: each fired event's time
    # and index, in firing order. None otherwise.
    log_t: Any = None
    log_z: Any = None


class CarryPack:
    """The loop carry as one flat array per dtype, the arrays of `SIDE` apart.

    XLA's CPU runtime pays per kernel (some 15-20 ns each) and gives every
    scalar of a loop carry a kernel of its own at the end of the body; a packed
    carry is written by one kernel per dtype. The recording buffers and the
    stage stay separate arrays: packing them in would make the packed array
    larger than 512 bytes, which moves the loop onto the slow threaded path.
    Host chunks hand the carry over packed too (`host_output.py`). Works on
    device arrays inside `jit` and on NumPy arrays on the host."""

    SIDE = ("buf_t", "buf_y", "pend_t", "pend_y")
    # Large fields touched only at events (the event log): each is a group of its own, so the
    # packed groups stay small and an iteration does not copy them.
    LOOSE = ("log_t", "log_z")

    def __init__(self, carry: Carry):
        leaves, self.treedef = jax.tree_util.tree_flatten(self._core(carry))
        self.index = jax.tree_util.tree_unflatten(self.treedef, list(range(len(leaves))))
        loose = [getattr(self.index, name) for name in self.LOOSE if getattr(carry, name) is not None]
        # `dtypes`: the dtype of each group (one per dtype of the packed leaves, then the loose ones).
        self.dtypes = sorted({np.dtype(leaf.dtype) for k, leaf in enumerate(leaves) if k not in loose}, key=str)
        packed = len(self.dtypes)
        self.dtypes += [np.dtype(leaves[k].dtype) for k in loose]
        self.slots = []  # per leaf: (group, start, size, shape)
        used = [0] * len(self.dtypes)
        for k, leaf in enumerate(leaves):
            n = int(np.prod(leaf.shape))
            g = packed + loose.index(k) if k in loose else self.dtypes.index(np.dtype(leaf.dtype))
            self.slots.append((g, used[g], n, tuple(leaf.shape)))
            used[g] += n

    def _core(self, carry: Carry) -> Carry:
        return carry._replace(**{name: None for name in self.SIDE})

    def side(self, carry: Carry) -> tuple:
        return tuple(getattr(carry, name) for name in self.SIDE)

    def pack(self, carry: Carry) -> tuple:
        leaves = jax.tree_util.tree_leaves(self._core(carry))
        groups = [[] for _ in self.dtypes]
        for leaf, (g, _, _, _) in zip(leaves, self.slots):
            groups[g].append(jnp.ravel(leaf).astype(self.dtypes[g]))
        return tuple(jnp.concatenate(parts) for parts in groups)

    def unpack(self, packs, side) -> Carry:
        leaves = [packs[g][start:start + n].reshape(shape) for g, start, n, shape in self.slots]
        carry = jax.tree_util.tree_unflatten(self.treedef, leaves)
        return carry._replace(**dict(zip(self.SIDE, side)))

    def field(self, packs, name: str):
        """One top-level field of the carry, read from (host) packs."""
        g, start, n, shape = self.slots[getattr(self.index, name)]
        return packs[g][start:start + n].reshape(shape)


class IntegerPack:
    """The carry with its integer and boolean leaves (counters, status, ticks,
    modes: nothing autodiff sees) packed into one int64 array; float leaves stay
    leaves of their own, so a checkpointed loop still tracks which are perturbed."""

    def __init__(self, carry: Carry):
        leaves, self.treedef = jax.tree_util.tree_flatten(carry)
        self.ints = [i for i, leaf in enumerate(leaves) if not jnp.issubdtype(leaf.dtype, jnp.inexact)]
        self.meta = [(np.dtype(leaves[i].dtype), tuple(leaves[i].shape), int(np.prod(leaves[i].shape)))
                     for i in self.ints]

    def split(self, carry: Carry) -> tuple:
        leaves = jax.tree_util.tree_leaves(carry)
        ints = set(self.ints)
        packed = jnp.concatenate([jnp.ravel(leaves[i]).astype(jnp.int64) for i in self.ints]) if self.ints \
            else jnp.zeros((0,), jnp.int64)
        return packed, tuple(leaf for i, leaf in enumerate(leaves) if i not in ints)

    def join(self, state) -> Carry:
        packed, floats = state
        parts, start = {}, 0
        for i, (dtype, shape, n) in zip(self.ints, self.meta):
            parts[i] = packed[start:start + n].reshape(shape).astype(dtype)
            start += n
        rest = iter(floats)
        leaves = [parts[i] if i in parts else next(rest) for i in range(len(self.ints) + len(floats))]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def packed_while(cond, body, c: Carry) -> Carry:
    """`lax.while_loop` over the carry packed one array per dtype (`CarryPack`)."""
    pack = CarryPack(c)

    def unpack(state):
        return pack.unpack(*state)

    def step(state):
        new = body(unpack(state))
        return pack.pack(new), pack.side(new)

    packs, side = jax.lax.while_loop(lambda state: cond(unpack(state)), step, (pack.pack(c), pack.side(c)))
    return pack.unpack(packs, side)
