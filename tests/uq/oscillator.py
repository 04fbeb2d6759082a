"""The damped oscillator x'' + c x' + k x = 0, x(0) = 1, x'(0) = 0 (unit mass), and its closed form."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import jaxonomy as jx


class Oscillator(jx.LeafSystem):
    def __init__(self, k=4.0, c=0.4, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("k", k)
        self.declare_dynamic_parameter("c", c)
        self.declare_continuous_state(default_value=jnp.array([1.0, 0.0]), ode=_rate)
        self.declare_continuous_state_output()


def _rate(time, state, k, c):
    x, v = state.continuous_state
    return jnp.array([v, -k * x - c * v])


def make_oscillator():
    builder = jx.DiagramBuilder()
    osc = builder.add(Oscillator(name="osc"))
    return builder.build(), {"x": osc.output_ports[0]}


def x_closed_form(t, k, c):
    """Underdamped (k > c^2 / 4) solution."""
    g = c / 2
    wd = np.sqrt(k - g ** 2)
    return np.exp(-g * t) * (np.cos(wd * t) + g / wd * np.sin(wd * t))


TIGHT = jx.SimulatorOptions(rtol=1e-10, atol=1e-12)
