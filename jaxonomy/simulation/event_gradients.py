"""Derivatives of event times with respect to parameters.

An event happens at the time t* where a guard g(t, x(t; p), p) crosses zero.
By the implicit-function theorem, differentiating g(t*(p), x(t*(p); p), p) = 0
in p gives

    dt*/dp = -(dg/dp at fixed t) / (dg/dt along the trajectory)

with

- dg/dt along the trajectory = ∂g/∂t + ∂g/∂x · f(t*, x, p), where f is the ODE
  right-hand side (the velocity of the state at the event);
- dg/dp at fixed t = ∂g/∂p + ∂g/∂x · ∂x/∂p (the state's sensitivity at t*).

Every partial is taken with JAX autodiff, so the functions here work under
`jax.jit` and `jax.vmap`. Callback signatures, shared by the whole module:

- `guard_fn(t, x, params) -> scalar` (or a vector for `event_time_jacobian`);
- `ode_rhs_fn(t, x, params) -> xdot`, with the structure of `x`;
- `state_at_event_fn(t, params) -> x`, the state as a function of time near the
  event (a closed form, or an ODE solve that JAX can differentiate).

A chain of events (each reset map feeding the next segment) is handled by
`multi_event_time_gradient`; a simulated system with a terminal event by
`simulate_with_event_time_grad`. The method and examples are in
`docs/event_gradients.md`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.errors import OptionsError, ShapeError

__all__ = [
    "event_time_gradient",
    "event_time_jacobian",
    "event_times_gradient",
    "multi_event_time_gradient",
    "vmap_event_time_gradient",
    "vmap_event_times_gradient",
    "simulate_with_event_time_grad",
    "EventTimeGradResult",
]

PyTree = Any
GuardFn = Callable[[Any, PyTree, PyTree], Any]
RhsFn = Callable[[Any, PyTree, PyTree], PyTree]
StateFn = Callable[[Any, PyTree], PyTree]
FlowFn = Callable[[Any, Any, PyTree, PyTree], PyTree]
ResetFn = Callable[[Any, PyTree, PyTree], PyTree]
_F = TypeVar("_F")


# -- helpers ------------------------------------------------------------------------------


def _as_float_tree(params: PyTree) -> PyTree:
    """Leaves as inexact arrays: `jax.grad` refuses integer inputs."""

    def convert(leaf):
        arr = jnp.asarray(leaf)
        if not jnp.issubdtype(arr.dtype, jnp.inexact):
            arr = arr.astype(jnp.result_type(float))
        return arr

    return jax.tree_util.tree_map(convert, params)


def _scalar_time(t: Any, name: str, hint: str) -> jax.Array:
    t = jnp.asarray(t, dtype=jnp.result_type(float))
    if t.shape != ():
        raise ShapeError(f"{name} must be a scalar, got shape {t.shape}; {hint}")
    return t


def _safe_denominator(denom: jax.Array, eps: float) -> jax.Array:
    """`denom`, with its magnitude raised to at least `eps` and its sign kept (0 counts as +)."""
    return jnp.where(jnp.abs(denom) < eps, jnp.where(denom < 0, -eps, eps), denom)


def _per_event(fn: _F | Sequence[_F], count: int, name: str) -> list[_F]:
    """One callback per event: a shared callable is repeated, a sequence must have `count` items."""
    if callable(fn) or fn is None:
        return [fn] * count
    fns = list(fn)
    if len(fns) != count:
        raise ShapeError(f"{name} has {len(fns)} entries but there are {count} event times; give one per event "
                         "or a single callable shared by all")
    return fns


def _check_state_like(xdot: PyTree, x: PyTree) -> None:
    ok = jax.tree_util.tree_structure(xdot) == jax.tree_util.tree_structure(x) and all(
        jnp.shape(a) == jnp.shape(b) for a, b in zip(jax.tree_util.tree_leaves(xdot), jax.tree_util.tree_leaves(x)))
    if not ok:
        shapes = jax.tree_util.tree_map(jnp.shape, xdot), jax.tree_util.tree_map(jnp.shape, x)
        raise ShapeError(f"ode_rhs_fn returned shapes {shapes[0]} but state_at_event_fn returned {shapes[1]}; "
                         "the right-hand side must have the structure and shapes of the state")


def _state_fn(state_at_event_fn: Any, ode_rhs_fn: RhsFn | None) -> StateFn:
    """`state_at_event_fn` in the `(t, params) -> x` form. Jaxonomy 3.1's forms are
    accepted too: a one-argument `params -> x`, or a constant state pytree (both
    need `ode_rhs_fn`, since they do not give the state as a function of time)."""
    if not callable(state_at_event_fn):
        if ode_rhs_fn is None:
            raise OptionsError("state_at_event_fn is a constant state, so ode_rhs_fn is needed for the velocity at "
                               "the event; pass ode_rhs_fn(t, x, params)")
        return lambda t, p: state_at_event_fn
    try:
        sig = inspect.signature(state_at_event_fn)
    except (TypeError, ValueError):  # no signature (some builtins): the documented (t, params) form
        return state_at_event_fn
    kinds = [q.kind for q in sig.parameters.values()]
    if inspect.Parameter.VAR_POSITIONAL in kinds:
        return state_at_event_fn
    positional = [q for q in sig.parameters.values()
                  if q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD) and q.default is q.empty]
    if len(positional) != 1:
        return state_at_event_fn
    if ode_rhs_fn is None:
        raise OptionsError("state_at_event_fn(params) takes no time, so ode_rhs_fn is needed for the velocity at "
                           "the event; pass ode_rhs_fn(t, x, params), or write state_at_event_fn(t, params)")
    return lambda t, p: state_at_event_fn(p)


def _ift_parts(guard_fn: GuardFn, ode_rhs_fn: RhsFn | None, state_at_event_fn: StateFn, t: jax.Array,
               params: PyTree) -> tuple[PyTree, jax.Array]:
    """(dg/dp at fixed t, dg/dt along the trajectory) of a scalar guard at `t`."""
    x = state_at_event_fn(t, params)
    g = guard_fn(t, x, params)
    if jnp.shape(g) != ():
        raise ShapeError(f"guard_fn must return a scalar, got shape {jnp.shape(g)}; for a vector of guards "
                         "use event_time_jacobian")
    if ode_rhs_fn is None:
        # The velocity of the given trajectory itself.
        xdot = jax.jvp(lambda s: state_at_event_fn(s, params), (t,), (jnp.ones_like(t),))[1]
    else:
        xdot = ode_rhs_fn(t, x, params)
        _check_state_like(xdot, x)
    dg_dt = jax.jvp(lambda s, y: guard_fn(s, y, params), (t, x), (jnp.ones_like(t), xdot))[1]
    dg_dp = jax.grad(lambda p: guard_fn(t, state_at_event_fn(t, p), p))(params)
    return dg_dp, dg_dt


def _leading_size(tree: PyTree, name: str) -> int:
    sizes = {jnp.shape(a)[0] if jnp.ndim(a) else None for a in jax.tree_util.tree_leaves(tree)}
    if None in sizes:
        raise ShapeError(f"{name} needs a leading batch axis on every leaf; a leaf is a scalar")
    if len(sizes) != 1:
        raise ShapeError(f"{name}: the leading batch sizes differ ({sorted(sizes)}); give every leaf the same "
                         "number of members")
    return sizes.pop()


def _check_batch(t: Any, params: PyTree, t_name: str) -> None:
    n_params = _leading_size(params, "params")
    n_t = _leading_size(jnp.asarray(t), t_name)
    if n_t != n_params:
        raise ShapeError(f"{t_name} has {n_t} members along its leading axis but params has {n_params}; "
                         "batch both over the same leading axis")


# -- one event -----------------------------------------------------------------------------


def event_time_gradient(
    guard_fn: GuardFn,
    ode_rhs_fn: RhsFn | None,
    t_event: Any,
    state_at_event_fn: StateFn,
    params: PyTree,
    *,
    eps: float = 1e-30,
) -> PyTree:
    """dt*/dp of one event time by the implicit-function theorem.

    Takes
    - `guard_fn(t, x, params) -> scalar`, zero at the event;
    - `ode_rhs_fn(t, x, params) -> xdot` (same structure as `x`), or `None` to
      take the velocity from `state_at_event_fn` by differentiating it in `t`;
    - `t_event`: the event time t* (a scalar, e.g. located by `simulate`);
    - `state_at_event_fn(t, params) -> x`: the state along the trajectory,
      differentiable in `params` (and in `t` when `ode_rhs_fn` is None). As in
      Jaxonomy 3.1 it may also be `params -> x` (one argument) or a constant
      state; both need `ode_rhs_fn` (`OptionsError` otherwise);
    - `params`: a pytree (a dict of arrays, a flat array, a float); integer
      leaves are treated as floats.

    Returns dt*/dp with the structure of `params`:
    `-(∂g/∂p + ∂g/∂x · ∂x/∂p) / (∂g/∂t + ∂g/∂x · f)`, everything at `t_event`.

    The denominator is the guard's rate of change along the trajectory. Where
    its magnitude is below `eps` (a grazing, tangential crossing, where t* is
    not differentiable) it is replaced by `eps` with its sign kept (0 counts as
    positive): the result is then huge (about 1/eps) rather than inf or NaN,
    and nothing is raised, so the function stays usable under `jit`/`vmap`.
    Check `abs(result)` yourself if grazing events are possible.

    Raises `ShapeError` (a `ValueError`) when `t_event` or the guard value is
    not a scalar, or `ode_rhs_fn` returns a different shape than the state.

    Example: a body dropped from height h hits the ground at t* = sqrt(2h/g).

    >>> import jax.numpy as jnp
    >>> grad = event_time_gradient(
    ...     lambda t, x, p: x[0],
    ...     lambda t, x, p: jnp.array([x[1], -p["g"]]),
    ...     jnp.sqrt(2 * 5.0 / 9.81),
    ...     lambda t, p: jnp.array([p["h"] - 0.5 * p["g"] * t**2, -p["g"] * t]),
    ...     {"h": 5.0, "g": 9.81},
    ... )
    >>> round(float(grad["h"]), 6), round(float(grad["g"]), 6)  # 1/sqrt(2gh), -t*/(2g)
    (0.100964, -0.05146)
    """
    params = _as_float_tree(params)
    state_at_event_fn = _state_fn(state_at_event_fn, ode_rhs_fn)
    t = _scalar_time(t_event, "t_event", "for several events use event_times_gradient or event_time_jacobian")
    dg_dp, dg_dt = _ift_parts(guard_fn, ode_rhs_fn, state_at_event_fn, t, params)
    denom = _safe_denominator(dg_dt, eps)
    return jax.tree_util.tree_map(lambda n: -n / denom, dg_dp)


def event_time_jacobian(
    guard_fn: GuardFn,
    ode_rhs_fn: RhsFn | None,
    t_event: Any,
    state_at_event_fn: StateFn,
    params: PyTree,
    *,
    eps: float = 1e-30,
) -> PyTree:
    """The Jacobian of m event times, one per component of a vector guard.

    `guard_fn(t, x, params)` returns an array of shape S (e.g. `(m,)`), and
    `t_event` has the same shape S: component i of the guard is zero at
    `t_event[i]` (each guard has its own crossing on the same trajectory
    `state_at_event_fn`). The other arguments are as in `event_time_gradient`.

    Returns a pytree with the structure of `params` whose leaves have shape
    `S + leaf.shape` (the `jax.jacfwd` convention): for a flat parameter
    vector of shape (n,) and m guards, an (m, n) matrix with entry [i, j] =
    dt_i/dp_j. A scalar guard with a scalar `t_event` gives the gradient.

    Raises `ShapeError` when the guard's shape differs from `t_event`'s.

    >>> import jax.numpy as jnp
    >>> # x = x0 exp(-k t) crosses c1 and c2: t_i = ln(x0/c_i)/k, so dt_i/dk = -t_i/k.
    >>> jac = event_time_jacobian(
    ...     lambda t, x, p: x - jnp.array([0.5, 0.25]),
    ...     lambda t, x, p: -p[0] * x,
    ...     jnp.log(jnp.array([2.0, 4.0])) / 2.0,
    ...     lambda t, p: p[1] * jnp.exp(-p[0] * t),
    ...     jnp.array([2.0, 1.0]),  # (k, x0)
    ... )
    >>> jac.shape
    (2, 2)
    """
    params = _as_float_tree(params)
    state_at_event_fn = _state_fn(state_at_event_fn, ode_rhs_fn)
    t_all = jnp.asarray(t_event, dtype=jnp.result_type(float))
    shape = t_all.shape
    x = state_at_event_fn(t_all.reshape(-1)[0], params)
    g_shape = jnp.shape(guard_fn(t_all.reshape(-1)[0], x, params))
    if g_shape != shape:
        raise ShapeError(f"guard_fn returned shape {g_shape} but t_event has shape {shape}; give one event time "
                         "per guard component")

    def one(t_i, i):
        guard_i = lambda t, y, p: jnp.reshape(guard_fn(t, y, p), (-1,))[i]  # noqa: E731
        return event_time_gradient(guard_i, ode_rhs_fn, t_i, state_at_event_fn, params, eps=eps)

    flat = t_all.reshape(-1)
    rows = jax.vmap(one)(flat, jnp.arange(flat.shape[0]))
    return jax.tree_util.tree_map(lambda a: a.reshape(shape + a.shape[1:]), rows)


def event_times_gradient(
    guard_fn: GuardFn | Sequence[GuardFn],
    ode_rhs_fn: RhsFn | None | Sequence[RhsFn | None],
    t_events: Any,
    state_at_event_fn: StateFn | Sequence[StateFn],
    params: PyTree,
    *,
    eps: float = 1e-30,
) -> PyTree:
    """dt_i*/dp of several event times, each treated on its own.

    `t_events` is a sequence (or 1-D array) of K event times. Each of
    `guard_fn`, `ode_rhs_fn` and `state_at_event_fn` is either one callable
    shared by every event (e.g. the K crossings of one threshold by one smooth
    trajectory) or a sequence of K callables, one per event (different guards,
    or one trajectory segment per event). Signatures are those of
    `event_time_gradient`.

    Returns a pytree with the structure of `params` whose leaves have shape
    `(K,) + leaf.shape`: row i is dt_i*/dp. Event i is differentiated with
    `state_at_event_fn` as given, so the effect of an earlier event's time on a
    later segment (a reset map) is only included if that function contains it;
    for chains of events use `multi_event_time_gradient`.

    Raises `ShapeError` when a sequence of callbacks has the wrong length, or as
    `event_time_gradient` does.

    >>> import jax.numpy as jnp
    >>> # sin(w t) = 0.5 at t = pi/(6w) and 5 pi/(6w): dt/dw = -t/w.
    >>> w = 2.0
    >>> d = event_times_gradient(
    ...     lambda t, x, p: x - 0.5,
    ...     lambda t, x, p: p * jnp.cos(p * t),
    ...     jnp.array([jnp.pi / 6, 5 * jnp.pi / 6]) / w,
    ...     lambda t, p: jnp.sin(p * t),
    ...     w,
    ... )
    >>> [round(float(v), 6) for v in d]
    [-0.1309, -0.654498]
    """
    params = _as_float_tree(params)
    times = jnp.asarray(t_events, dtype=jnp.result_type(float))
    if times.ndim != 1:
        raise ShapeError(f"t_events must be a 1-D sequence of event times, got shape {times.shape}")
    count = times.shape[0]
    if callable(guard_fn) and (ode_rhs_fn is None or callable(ode_rhs_fn)) and callable(state_at_event_fn):
        return jax.vmap(lambda t: event_time_gradient(guard_fn, ode_rhs_fn, t, state_at_event_fn, params,
                                                      eps=eps))(times)
    guards = _per_event(guard_fn, count, "guard_fn")
    rhss = _per_event(ode_rhs_fn, count, "ode_rhs_fn")
    states = _per_event(state_at_event_fn, count, "state_at_event_fn")
    rows = [event_time_gradient(g, f, times[i], s, params, eps=eps)
            for i, (g, f, s) in enumerate(zip(guards, rhss, states))]
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *rows)


# -- a chain of events ---------------------------------------------------------------------


def _value_and_time_derivative(residual: Callable, t: jax.Array, args: PyTree) -> tuple[jax.Array, jax.Array]:
    # Forward mode, so a flow that only supports jvp (e.g. diffrax with ForwardMode) works.
    return jax.jvp(lambda s: residual(s, args), (t,), (jnp.ones_like(t),))


def _implicit_time(residual: Callable[[jax.Array, PyTree], jax.Array], eps: float, newton_steps: int):
    """t(args) defined by residual(t, args) = 0, as a function JAX differentiates by the IFT.

    The primal value is the given time, optionally polished by Newton steps; the
    derivative is -(∂r/∂args · dargs) / (∂r/∂t), so composing these functions
    gives total derivatives through every earlier event."""

    def polish(t, args):
        def step(_, s):
            r, r_t = _value_and_time_derivative(residual, s, args)
            return s - r / _safe_denominator(r_t, eps)

        return jax.lax.fori_loop(0, newton_steps, step, t) if newton_steps else t

    @jax.custom_jvp
    def root(t, args):
        return polish(t, args)

    @root.defjvp
    def root_jvp(primals, tangents):
        t, args = primals
        _, dargs = tangents  # the guess's tangent is ignored: the root does not depend on it
        t_star = root(t, args)
        r_t = _value_and_time_derivative(residual, t_star, args)[1]
        r_dot = jax.jvp(lambda a: residual(t_star, a), (args,), (dargs,))[1]
        return t_star, -r_dot / _safe_denominator(r_t, eps)

    return root


def multi_event_time_gradient(
    guard_fn: GuardFn | Sequence[GuardFn],
    flow_fn: FlowFn | Sequence[FlowFn],
    reset_fn: ResetFn | Sequence[ResetFn],
    t_events: Any,
    initial_state_fn: Callable[[PyTree], PyTree],
    params: PyTree,
    *,
    t0: float = 0.0,
    eps: float = 1e-30,
    newton_steps: int = 0,
) -> PyTree:
    """Total derivatives of a chain of K events, each reset feeding the next segment.

    The trajectory starts at `t0` from `initial_state_fn(params)`. Segment k
    (k = 0..K-1) starts at time s_k (t0, then the previous event time) from
    the state x_k⁺ and follows `flow_fn(t, s_k, x_k⁺, params) -> x(t)` (a closed
    form, or an ODE solve JAX can differentiate in every argument). Its event
    is the time t_k where `guard_fn(t, x(t), params)` is zero; then
    `reset_fn(t_k, x(t_k), params)` gives x_{k+1}⁺ for the next segment.
    `guard_fn`, `flow_fn` and `reset_fn` may each be one callable or a
    sequence of K callables (one per event; the last reset is never used).

    `t_events` holds the K event times (e.g. from `simulate`). Each is wrapped
    as an implicit function of (s_k, x_k⁺, params) whose derivative comes from
    the implicit-function theorem, and the chain is differentiated with
    `jax.jacfwd`, so dt_k/dp includes every path through earlier event times
    and reset maps:
    dt_k/dp = -(∂g/∂p + ∂g/∂x · dx(t_k)/dp) / (dg/dt along segment k), where
    dx(t_k)/dp at fixed t_k carries ds_k/dp = dt_{k-1}/dp and dx_k⁺/dp.
    With `newton_steps > 0` the given times are first refined by that many
    Newton steps on each guard (useful when they are only approximate; a
    guess far off may converge to another root, such as the previous event).

    Returns a pytree with the structure of `params` whose leaves have shape
    `(K,) + leaf.shape`: row k-1 is d(k-th event time)/dp. Callbacks must take
    everything that depends on `params` through their `params` argument.
    The denominator is guarded by `eps` as in `event_time_gradient`.

    Raises `ShapeError` when `t_events` is not 1-D or a sequence of callbacks
    has the wrong length.

    Example: a ball dropped from h = 5 with restitution e; the second bounce
    is at t_2 = sqrt(2h/g) (1 + 2e), so dt_2/de = 2 sqrt(2h/g).

    >>> import jax.numpy as jnp
    >>> def flow(t, s, x, p):
    ...     dt = t - s
    ...     return jnp.array([x[0] + x[1] * dt - 0.5 * p["g"] * dt**2, x[1] - p["g"] * dt])
    >>> t1 = jnp.sqrt(2 * 5.0 / 9.81)
    >>> d = multi_event_time_gradient(
    ...     lambda t, x, p: x[0], flow, lambda t, x, p: jnp.array([0.0, -p["e"] * x[1]]),
    ...     [t1, t1 * (1 + 2 * 0.8)], lambda p: jnp.array([5.0, 0.0]), {"g": 9.81, "e": 0.8})
    >>> round(float(d["e"][1]), 6), round(float(2 * t1), 6)
    (2.019275, 2.019275)
    """
    params = _as_float_tree(params)
    times = jnp.asarray(t_events, dtype=jnp.result_type(float))
    if times.ndim != 1:
        raise ShapeError(f"t_events must be a 1-D sequence of event times, got shape {times.shape}")
    count = times.shape[0]
    guards = _per_event(guard_fn, count, "guard_fn")
    flows = _per_event(flow_fn, count, "flow_fn")
    resets = _per_event(reset_fn, count, "reset_fn")
    if not all(callable(f) for f in guards + flows + resets):
        bad = [n for n, fs in (("guard_fn", guards), ("flow_fn", flows), ("reset_fn", resets))
               if not all(callable(f) for f in fs)]
        raise TypeError(f"multi_event_time_gradient: {', '.join(bad)} must be callables (or sequences of one "
                        "callable per event), e.g. guard_fn=lambda t, x, p: x[0]")

    def chain(p):
        start, x_start = jnp.asarray(t0, dtype=times.dtype), initial_state_fn(p)
        out = []
        for k in range(count):
            def residual(t, args, guard=guards[k], flow=flows[k]):
                s, x_s, q = args
                return guard(t, flow(t, s, x_s, q), q)

            t_k = _implicit_time(residual, eps, newton_steps)(times[k], (start, x_start, p))
            out.append(t_k)
            if k + 1 < count:
                x_start = resets[k](t_k, flows[k](t_k, start, x_start, p), p)
                start = t_k
        return jnp.stack(out)

    return jax.jacfwd(chain)(params)


# -- batched -------------------------------------------------------------------------------


def vmap_event_time_gradient(
    guard_fn: GuardFn,
    ode_rhs_fn: RhsFn | None,
    t_event: Any,
    state_at_event_fn: StateFn,
    params: PyTree,
    *,
    eps: float = 1e-30,
) -> PyTree:
    """`event_time_gradient` for N parameter sets at once, with `jax.vmap`.

    `t_event` has shape (N,) and every leaf of `params` a leading axis of size
    N: member i is the event at `t_event[i]` under the parameters `params[i]`.
    Returns the gradients stacked along that axis (leaves `(N,) + leaf.shape`).

    Raises `ShapeError` when the leading sizes differ or a leaf has no batch axis.
    """
    params = _as_float_tree(params)
    _check_batch(t_event, params, "t_event")
    return jax.vmap(lambda t, p: event_time_gradient(guard_fn, ode_rhs_fn, t, state_at_event_fn, p, eps=eps))(
        jnp.asarray(t_event, dtype=jnp.result_type(float)), params)


def vmap_event_times_gradient(
    guard_fn: GuardFn | Sequence[GuardFn],
    ode_rhs_fn: RhsFn | None | Sequence[RhsFn | None],
    t_events: Any,
    state_at_event_fn: StateFn | Sequence[StateFn],
    params: PyTree,
    *,
    eps: float = 1e-30,
) -> PyTree:
    """`event_times_gradient` for N parameter sets at once, with `jax.vmap`.

    `t_events` has shape (N, K) (K events per member) and every leaf of
    `params` a leading axis of size N. Returns leaves of shape
    `(N, K) + leaf.shape`.

    Raises `ShapeError` when the leading sizes differ or `t_events` is not 2-D.
    """
    params = _as_float_tree(params)
    times = jnp.asarray(t_events, dtype=jnp.result_type(float))
    if times.ndim != 2:
        raise ShapeError(f"t_events must have shape (N, K), got {times.shape}")
    _check_batch(times, params, "t_events")
    return jax.vmap(lambda t, p: event_times_gradient(guard_fn, ode_rhs_fn, t, state_at_event_fn, p, eps=eps))(
        times, params)


# -- through the simulator -----------------------------------------------------------------


class EventTimeGradResult(NamedTuple):
    """What `simulate_with_event_time_grad` returns.

    - `results`: the `SimulationResults` of the host run;
    - `event_time`: the final time of the run (the terminal event's time when
      `terminated`, else the end of `t_span`);
    - `gradient`: d(event_time)/d(params), with the structure of `params`;
    - `terminated`: whether a terminal event ended the run before `t_span[1]`.
    """

    results: Any
    event_time: float
    gradient: PyTree
    terminated: bool


def simulate_with_event_time_grad(
    system: Any,
    context_fn: Callable[[PyTree], Any],
    t_span: tuple[float, float],
    params: PyTree,
    *,
    options: Any = None,
    recorded_signals: dict | None = None,
) -> EventTimeGradResult:
    """Simulate a run that ends at a terminal zero crossing, and differentiate its end time.

    `context_fn(params) -> context` builds the initial context (parameters and
    initial state) from a pytree `params`. The run is simulated once on the
    host (with `options` and `recorded_signals`, as `simulate` takes them) for
    the results; the gradient comes from `jax.jacfwd` of the final time
    through a second, traced run in forward mode (`diff_mode="forward"`): the
    simulator locates events differentiably, so this is the implicit-function
    derivative of the terminal event's time, including every earlier event.

    When no terminal event fires the run ends at `t_span[1]`, which does not
    depend on `params`: the gradient is zero and `terminated` is False (a
    terminal event exactly at `t_span[1]` is reported this way too).

    Returns `EventTimeGradResult(results, event_time, gradient, terminated)`.
    Raises `OptionsError` when `options.return_context` is False, and what
    `simulate` raises.
    """
    from .options import SimulatorOptions
    from .simulator import simulate

    options = options or SimulatorOptions()
    if not options.return_context:
        raise OptionsError("simulate_with_event_time_grad reads the final time from the final context; "
                           "keep SimulatorOptions(return_context=True)")
    params = _as_float_tree(params)
    results = simulate(system, context_fn(params), t_span, options=options, recorded_signals=recorded_signals)
    t_end = float(np.asarray(t_span[1]))
    event_time = float(np.asarray(results.context.time))
    terminated = event_time < t_end
    if not terminated:
        return EventTimeGradResult(results, event_time, jax.tree_util.tree_map(jnp.zeros_like, params), False)
    forward = options.replace(enable_autodiff=False, diff_mode="forward")

    def final_time(p):
        return simulate(system, context_fn(p), t_span, options=forward).context.time

    return EventTimeGradResult(results, event_time, jax.jacfwd(final_time)(params), True)
