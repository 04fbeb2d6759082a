"""`LeafState`: the state of one block, as an immutable pytree."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["LeafState"]


def _like(new: Any, old: Any) -> Any:
    """`new` reshaped leaf by leaf to the structure and shapes of `old`."""
    if old is None:
        return new
    return jax.tree_util.tree_map(
        lambda o, n: jnp.reshape(jnp.asarray(n, dtype=jnp.result_type(o)), jnp.shape(o)),
        old,
        new,
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LeafState:
    """Continuous state, discrete state, integer mode and cached values of a block."""

    name: str = dataclasses.field(default="", metadata=dict(static=True))
    continuous_state: Any = None
    discrete_state: Any = None
    mode: Any = None
    cache: tuple = ()

    def with_continuous_state(self, value: Any) -> "LeafState":
        return dataclasses.replace(self, continuous_state=_like(value, self.continuous_state))

    def with_discrete_state(self, value: Any) -> "LeafState":
        return dataclasses.replace(self, discrete_state=_like(value, self.discrete_state))

    @classmethod
    def trusted(cls, name: str, continuous_state, discrete_state, mode, cache) -> "LeafState":
        """A state built from values known to be right, without the dataclass's
        per-field checks (some 1 us less: the simulator builds one per block on
        every call)."""
        self = object.__new__(cls)
        self.__dict__.update(name=name, continuous_state=continuous_state, discrete_state=discrete_state,
                             mode=mode, cache=cache)
        return self

    def with_mode(self, mode: Any) -> "LeafState":
        return dataclasses.replace(self, mode=jnp.asarray(mode, dtype=jnp.int64))

    def with_cached_value(self, index: int, value: Any) -> "LeafState":
        cache = list(self.cache)
        cache[index] = value
        return dataclasses.replace(self, cache=tuple(cache))

    @property
    def has_continuous_state(self) -> bool:
        return self.continuous_state is not None

    @property
    def has_discrete_state(self) -> bool:
        return self.discrete_state is not None

    @property
    def has_mode(self) -> bool:
        return self.mode is not None

    @property
    def num_continuous_states(self) -> int:
        if self.continuous_state is None:
            return 0
        return sum(int(jnp.size(x)) for x in jax.tree_util.tree_leaves(self.continuous_state))

    @property
    def num_discrete_states(self) -> int:
        if self.discrete_state is None:
            return 0
        return sum(int(jnp.size(x)) for x in jax.tree_util.tree_leaves(self.discrete_state))
