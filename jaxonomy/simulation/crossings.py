"""Zero crossings: which guards have fired, and where between two step fractions.

`triggered` tests guard values against each event's direction; `search`
shrinks a bracket around the first crossing on a step's dense output. Both
run inside the hybrid loop's compiled program (`hybrid_loop.py`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["DIRECTION_CODES", "TINY", "search", "triggered", "while_closed"]

DIRECTION_CODES = {"crosses_zero": 0, "positive_then_non_positive": 1, "negative_then_non_negative": 2,
                   "edge_detection": 3, "none": 4}
TINY = 1e-300


def triggered(codes: np.ndarray, w0, w1):
    """Which guards fire between guard values w0 and w1, per direction code. The
    codes are static, so only the tests that occur are built (one expression for
    the usual single direction, no table to gather from: fewer kernels per step)."""
    if codes.size == 0:
        return jnp.zeros((0,), dtype=bool)
    # A guard left at exactly zero carries the sign it moves towards as +-TINY;
    # staying at zero is not a crossing.
    def down():
        return (w0 > 0) & ((w1 < 0) | ((w1 == 0) & (w0 > TINY)))

    def up():
        return (w0 < 0) & ((w1 > 0) | ((w1 == 0) & (w0 < -TINY)))

    tests = {0: lambda: down() | up(), 1: down, 2: up, 3: lambda: w0 != w1,
             4: lambda: jnp.zeros(jnp.shape(w0), dtype=bool)}
    present = [int(c) for c in np.unique(codes)]
    out = tests[present[0]]()
    for code in present[1:]:
        out = jnp.where(jnp.asarray(codes == code), tests[code](), out)
    return out



def while_closed(cond, body, init, closure):
    """`lax.while_loop` of `cond(state, closure)` and `body(state, closure)`, with
    the float64 arrays of `closure` handed to the loop as one array.

    Every array a loop body closes over becomes an operand of XLA's loop, and
    each operand that is a piece of a packed carry costs a kernel to cut out
    before the loop starts (some 20 per event in the search). One packed array
    costs one; the search loop is small enough for XLA to compile into a single
    kernel (docs/architecture.md), so unpacking inside is free."""
    leaves, treedef = jax.tree_util.tree_flatten(closure)
    which = [i for i, a in enumerate(leaves) if isinstance(a, jax.Array) and a.dtype == jnp.float64]
    if len(which) < 2:
        return jax.lax.while_loop(lambda s: cond(s, closure), lambda s: body(s, closure), init)
    shapes = [leaves[i].shape for i in which]
    packed = jnp.concatenate([jnp.ravel(leaves[i]) for i in which])

    def unpacked(flat):
        out, at = list(leaves), 0
        for i, shape in zip(which, shapes):
            size = int(np.prod(shape))
            out[i] = flat[at:at + size].reshape(shape)
            at += size
        return jax.tree_util.tree_unflatten(treedef, out)

    return jax.lax.while_loop(lambda s: cond(s, unpacked(packed)), lambda s: body(s, unpacked(packed)), init)


def search(lo, hi, closure, guard_values, codes: np.ndarray, max_bisections: int):
    """The bracket (lo, hi), in step fractions, shrunk around the first crossing to
    the rounding of time: no guard has triggered at lo, one has at hi.

    Regula falsi on the first triggered guard with the Anderson-Bjorck
    correction (when one end stays twice, its guard value is scaled down, so
    the next point lands beyond the root): a few iterations on smooth guards.
    Whenever two iterations fail to halve the bracket, the next one bisects, so
    a guard that jumps is located too, with at most `zc_bisection_loop_count`
    bisections (`max_bisections`). Run it on stopped gradients: the event time's
    derivative comes from the implicit function theorem (`HybridLoop._implicit_theta`).

    `closure` = (dense, t_a, h, rest, params, ext, w0, active) is what the guards
    read, handed to the loop packed (`while_closed`); `guard_values(closure,
    theta)` gives every guard at step fraction theta, and `w0` are the guards at
    the bracket's start."""
    w0, active = closure[6], closure[7]
    first = jnp.argmax(triggered(codes, w0, guard_values(closure, hi)) & active)

    # The loop state is one vector, (lo, hi, g_lo, g_hi, side, width one and two
    # iterations ago, bisections so far), updated by one select: XLA then reads the
    # guard values once per iteration, and the body stays small enough to compile
    # into a single kernel (docs/architecture.md). `side` is +1 when hi moved last.
    eps = np.finfo(np.float64).eps

    def cond(state, cl):
        lo, hi, n_bisect = state[0], state[1], state[7]
        # Until the bracket is a few ulps of time (or of the step fraction) wide, or
        # the bisections are spent.
        t_a, h = cl[0][1], cl[0][2]
        return ((hi - lo) * jnp.abs(h) > 4 * eps * jnp.abs(t_a + hi * h)) & (hi - lo > 2 * eps * hi) & \
            (n_bisect < max_bisections)

    def body(state, cl):
        lo, hi, g_lo, g_hi, side, width_1, width_2, n_bisect = (state[k] for k in range(8))
        denom = g_hi - g_lo
        secant = hi - g_hi * (hi - lo) / jnp.where(denom != 0, denom, 1.0)
        ok = (denom != 0) & (secant >= lo) & (secant <= hi) & (hi - lo <= 0.5 * width_2)
        # The point keeps a margin from both ends: 2**-20 of the bracket, an ulp at
        # least. Regula falsi converges from one side and leaves the other end where
        # it was; once that side is at the root, the secant lands on it, and the
        # point put the margin across closes the bracket to the margin (a few such
        # steps reach the resolution). A secant point at an end used to be refused
        # for a bisection, which halves the far side only: balls bounced up to
        # 4e-12 s late (mean 80 ulps over 108 bounces with Dopri5) once the 40
        # bisections were spent.
        margin = jnp.maximum(eps * hi, (hi - lo) * 2.0**-20)
        th = jnp.where(ok, jnp.clip(secant, lo + margin, hi - margin), 0.5 * (lo + hi))
        w = guard_values(cl[0], th)
        found = jnp.any(triggered(codes, cl[0][6], w) & cl[0][7])
        g_th = w[cl[1]]
        # Anderson-Bjorck: the end that stays a second time has its value scaled by
        # 1 - g_new / g_replaced (by 1/2 when that is not positive).
        keep_lo = jnp.where(side == 1, 1 - g_th / jnp.where(g_hi != 0, g_hi, 1.0), 1.0)
        keep_hi = jnp.where(side == -1, 1 - g_th / jnp.where(g_lo != 0, g_lo, 1.0), 1.0)
        keep_lo = jnp.where(keep_lo > 0, keep_lo, 0.5)
        keep_hi = jnp.where(keep_hi > 0, keep_hi, 0.5)
        n = n_bisect + jnp.where(ok, 0.0, 1.0)
        moved_hi = jnp.stack([lo, th, g_lo * keep_lo, g_th, 1.0, hi - lo, width_1, n])
        moved_lo = jnp.stack([th, hi, g_th, g_hi * keep_hi, -1.0, hi - lo, width_1, n])
        return jnp.where(found, moved_hi, moved_lo)

    cl = (closure, first)
    width = hi - lo
    init = jnp.stack([lo, hi, guard_values(closure, lo)[first], guard_values(closure, hi)[first], 0.0, 2 * width,
                      4 * width, 0.0])
    state = while_closed(cond, body, init, cl)
    return state[0], state[1]
