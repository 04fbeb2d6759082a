"""The MLP block: a NumPy forward pass, jax.grad through jx.simulate against finite differences, a fit with optax."""

from __future__ import annotations

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import MLP, Adder, Clock, Integrator, Sine, SumOfSquares


def test_forward_pass_matches_numpy_and_weights_are_one_parameter():
    mlp = MLP(in_size=3, out_size=2, width_size=5, depth=2, seed=3, activation_str="tanh")
    ctx = mlp.create_context()
    assert list(ctx.parameters) == ["weights"]
    flat = ctx.parameters["weights"]
    assert flat.shape == (mlp.n_weights,) == (5 * 3 + 5 + 5 * 5 + 5 + 2 * 5 + 2,)
    w = mlp.layers(flat)
    assert [layer["W"].shape for layer in w] == [(5, 3), (5, 5), (2, 5)]
    u = np.array([0.3, -1.2, 0.8])
    h = u
    for layer in w[:-1]:
        h = np.tanh(np.asarray(layer["W"]) @ h + np.asarray(layer["b"]))
    ref = np.asarray(w[-1]["W"]) @ h + np.asarray(w[-1]["b"])
    np.testing.assert_allclose(mlp.apply(flat, u), ref, rtol=1e-14)
    np.testing.assert_allclose(mlp.apply(w, u), ref, rtol=1e-14)
    # Same seed, same weights; another seed, others.
    again = MLP(3, 2, 5, 2, seed=3, activation_str="tanh").create_context().parameters["weights"]
    np.testing.assert_array_equal(again, flat)
    assert not np.allclose(mlp.init_weights(4), flat)
    # depth 0 is one affine layer; relu by default.
    lin = MLP(2, 1, 7, 0)
    wl = lin.layers(lin.create_context().parameters["weights"])
    assert len(wl) == 1 and wl[0]["W"].shape == (1, 2)


def _fit_diagram():
    """J = integral over [0, 1] of |MLP(t) - sin(2 pi t)|^2 dt."""
    b = jx.DiagramBuilder()
    clock = b.add(Clock(name="clock"))
    mlp = b.add(MLP(1, 1, width_size=16, depth=2, seed=0, activation_str="tanh", name="mlp"))
    target = b.add(Sine(frequency=2 * np.pi, name="target"))
    err = b.add(Adder(2, operators="+-", name="err"))
    sq = b.add(SumOfSquares(name="sq"))
    cost = b.add(Integrator(0.0, name="cost"))
    b.connect(clock.output_ports[0], mlp.input_ports[0])
    b.connect(mlp.output_ports[0], err.input_ports[0])
    b.connect(target.output_ports[0], err.input_ports[1])
    b.connect(err.output_ports[0], sq.input_ports[0])
    b.connect(sq.output_ports[0], cost.input_ports[0])
    diagram = b.build()
    ctx = diagram.create_context()

    def loss(weights, options):
        res = jx.simulate(diagram, ctx.with_parameter("mlp.weights", weights), (0.0, 1.0), options=options)
        return res.context[cost.system_id].continuous_state

    return mlp, loss


def test_gradient_through_simulate_matches_finite_differences():
    mlp, loss = _fit_diagram()
    opts = jx.SimulatorOptions(enable_autodiff=True, rtol=1e-10, atol=1e-12)
    w0 = mlp.create_context().parameters["weights"]
    g = jax.grad(lambda w: loss(w, opts))(w0)
    eps = 1e-5

    # One weight: W[3, 7] of the second layer, found in the flat vector by marking it.
    marker = mlp.layers(jnp.zeros_like(w0))
    marker = (marker[0], {**marker[1], "W": marker[1]["W"].at[3, 7].set(1.0)}, *marker[2:])
    e = jax.flatten_util.ravel_pytree(marker)[0]
    k = int(np.argmax(np.asarray(e)))
    fd = (float(loss(w0 + eps * e, opts)) - float(loss(w0 - eps * e, opts))) / (2 * eps)
    assert g.shape == w0.shape
    assert float(g[k]) == pytest.approx(fd, rel=1e-5, abs=1e-10)
    assert float(g[k]) == float(mlp.layers(g)[1]["W"][3, 7]) != 0.0


def test_fits_a_sine_with_optax_through_simulate():
    mlp, loss = _fit_diagram()
    opts = jx.SimulatorOptions(enable_autodiff=True, rtol=1e-6, atol=1e-8)
    w = mlp.create_context().parameters["weights"]
    optimiser = optax.adam(1e-2)
    state = optimiser.init(w)

    @jax.jit
    def step(w, state):
        value, g = jax.value_and_grad(lambda w: loss(w, opts))(w)
        updates, state = optimiser.update(g, state, w)
        return optax.apply_updates(w, updates), state, value

    first = None
    for _ in range(300):
        w, state, value = step(w, state)
        first = float(value) if first is None else first
    final = float(loss(w, opts))
    assert first > 0.3  # the initial network is far from the sine (J of the sine alone is 0.5)
    assert final < 1e-2 * first, (first, final)
    t = np.linspace(0.0, 1.0, 11)
    fitted = np.array([float(mlp.apply(w, ti)[0]) for ti in t])
    np.testing.assert_allclose(fitted, np.sin(2 * np.pi * t), atol=0.1)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(in_size=0, out_size=1, width_size=4, depth=1), "MLP 'n': in_size=0 must be an integer >= 1"),
    (dict(in_size=1, out_size=1, width_size=4, depth=-1), "MLP 'n': depth=-1 must be an integer >= 0"),
    (dict(in_size=1, out_size=1, width_size=4, depth=1, activation_str="swish"),
     "MLP 'n': activation_str='swish' is not one of ['relu'"),
])
def test_validation_messages(kwargs, needle):
    with pytest.raises(ParameterError) as err:
        MLP(name="n", **kwargs)
    assert needle in str(err.value)
