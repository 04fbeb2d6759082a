"""Neural-network blocks: a multilayer perceptron whose weights are one dynamic parameter.

All weights and biases live in the context as the single parameter `weights`,
a flat vector (the layers `{"W": (fan_out, fan_in), "b": (fan_out,)}` raveled
with `jax.flatten_util.ravel_pytree`; `MLP.layers` unravels it), so `jax.grad`
of a loss computed by `jx.simulate` with respect to them works, optax updates
them like any array, and a trained set is swapped in without recompiling:

```python
import jax
import jaxonomy as jx
from jaxonomy.library import MLP

mlp = MLP(in_size=2, out_size=1, width_size=16, depth=2, seed=0)
weights = mlp.init_weights(seed=1)              # a flat vector of mlp.n_weights values
y = mlp.apply(weights, jax.numpy.ones(2))        # the block's function, outside a diagram
first_layer = mlp.layers(weights)[0]["W"]        # (16, 2)
```
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..framework.allocation import check_elements
from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import resolve

__all__ = ["MLP", "ACTIVATIONS"]

ACTIVATIONS: dict[str, Callable] = {
    "relu": jax.nn.relu,
    "tanh": jnp.tanh,
    "sigmoid": jax.nn.sigmoid,
    "softplus": jax.nn.softplus,
    "gelu": jax.nn.gelu,
    "silu": jax.nn.silu,
    "elu": jax.nn.elu,
    "identity": lambda x: x,
}


@block_info(
    category="ml",
    summary="Multilayer perceptron y = MLP(u), a feedthrough block with trainable weights.",
    description=(
        "depth hidden layers of width_size units, each h = activation(W h + b), then a linear output layer "
        "(depth = 0 is one affine map). The input is flattened to a vector of in_size; the output is a vector "
        "of out_size. Weights are initialised from seed like common deep-learning libraries (uniform in "
        "+-1/sqrt(fan_in)) and held as one dynamic parameter 'weights', a flat vector of all the layers' W "
        "and b (MLP.layers(weights) unravels it into a tuple of {'W', 'b'} dicts): change it with "
        "context.with_parameter, differentiate a simulation with respect to it, or batch over it. "
        "MLP.apply(weights, u) evaluates the network outside a diagram."
    ),
    parameters={
        "in_size": ParamDoc("Number of inputs (the input is flattened to this size).", type="int"),
        "out_size": ParamDoc("Number of outputs.", type="int"),
        "width_size": ParamDoc("Units per hidden layer.", type="int"),
        "depth": ParamDoc("Number of hidden layers (0: a single affine layer).", type="int"),
        "seed": ParamDoc("Seed of the weight initialisation.", type="int"),
        "activation_str": ParamDoc("Activation of the hidden layers.", choices=tuple(ACTIVATIONS)),
    },
    inputs=[PortDoc("in_0", "Input u, in_size values.", shape="(in_size,)")],
    outputs=[PortDoc("out_0", "Network output.", shape="(out_size,)")],
    example="MLP(in_size=2, out_size=1, width_size=16, depth=2, seed=0, activation_str='tanh')",
    example_args={"in_size": 1, "out_size": 1, "width_size": 4, "depth": 2},
)
class MLP(LeafSystem):
    def __init__(self, in_size, out_size, width_size, depth, seed=0, activation_str="relu", **kwargs):
        super().__init__(**kwargs)
        self.in_size = self._size("in_size", in_size, 1)
        self.out_size = self._size("out_size", out_size, 1)
        self.width_size = self._size("width_size", width_size, 1)
        self.depth = self._size("depth", depth, 0)
        seed = self._size("seed", seed, 0)
        if activation_str not in ACTIVATIONS:
            raise ParameterError(f"MLP '{self.name}': activation_str={activation_str!r} is not one of "
                                 f"{list(ACTIVATIONS)}")
        self._activation = ACTIVATIONS[activation_str]
        sizes = self.layer_sizes
        check_elements(self, f"width_size={self.width_size}, depth={self.depth}",
                       float(sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))),
                       "Use a narrower or shallower network")
        self.declare_static_parameters(in_size=self.in_size, out_size=self.out_size, width_size=self.width_size,
                                       depth=self.depth, seed=seed, activation_str=activation_str)
        flat, self._unravel = ravel_pytree(self._init_layers(seed))
        self.n_weights = int(flat.size)
        self.declare_dynamic_parameter("weights", flat)
        self.declare_input_port()
        self.declare_output_port(lambda t, s, u, weights: self.apply(weights, u), requires_inputs=True)

    def _size(self, name: str, value: Any, minimum: int) -> int:
        value = resolve(value)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            raise ParameterError(f"MLP '{self.name}': {name}={value!r} must be an integer >= {minimum}")
        return int(value)

    @property
    def layer_sizes(self) -> list[int]:
        return [self.in_size] + [self.width_size] * self.depth + [self.out_size]

    def init_weights(self, seed: int = 0) -> jnp.ndarray:
        """Fresh weights as the flat vector the parameter holds: per layer W, b uniform in +-1/sqrt(fan_in)."""
        return ravel_pytree(self._init_layers(seed))[0]

    def layers(self, weights) -> tuple[dict[str, jnp.ndarray], ...]:
        """The flat weight vector as a tuple of `{"W", "b"}` layers (a tuple of layers passes through)."""
        if isinstance(weights, (tuple, list)):
            return tuple(weights)
        return self._unravel(jnp.asarray(weights))

    def _init_layers(self, seed: int) -> tuple[dict[str, jnp.ndarray], ...]:
        sizes = self.layer_sizes
        keys = jax.random.split(jax.random.PRNGKey(seed), len(sizes) - 1)
        layers = []
        for key, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:]):
            kw, kb = jax.random.split(key)
            lim = 1.0 / np.sqrt(fan_in)
            layers.append({"W": jax.random.uniform(kw, (fan_out, fan_in), jnp.float64, -lim, lim),
                           "b": jax.random.uniform(kb, (fan_out,), jnp.float64, -lim, lim)})
        return tuple(layers)

    def apply(self, weights, u) -> jnp.ndarray:
        """The network's output for input u with the given weights (flat, or a tuple of layers)."""
        weights = self.layers(weights)
        h = jnp.reshape(jnp.asarray(u, float), (self.in_size,))
        for layer in weights[:-1]:
            h = self._activation(layer["W"] @ h + layer["b"])
        return weights[-1]["W"] @ h + weights[-1]["b"]
