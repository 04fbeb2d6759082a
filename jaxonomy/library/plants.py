"""Plants: classic ODE models as blocks (pendulum, cart-pole, quadrotor, Lorenz, ...).

Every plant is a `LeafSystem` whose physical parameters are dynamic (change
them in a context without recompiling, differentiate, batch) and whose output
is its continuous state unless said otherwise. Plants that are driven by a
physical quantity (a torque, a force, thrusts) have an input `u`; for some it
is optional (`input_port=True`). `jaxonomy.models` re-exports them.

```python
import jaxonomy as jx
from jaxonomy.library import VanDerPol

vdp = VanDerPol(mu=2.0)
res = jx.simulate(vdp, vdp.create_context(), (0.0, 10.0), recorded_signals={"x": vdp.output_ports[0]})
```
"""

from __future__ import annotations

import abc
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info

__all__ = [
    "Pendulum",
    "VanDerPol",
    "BouncingBall",
    "LotkaVolterra",
    "FitzHughNagumo",
    "Lorenz",
    "CartPole",
    "PlanarQuadrotor",
    "Acrobot",
    "ArenstorfOrbit",
]


def _initial(label: str, value: Any, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ParameterError(f"{label}: x0 must have {n} entries, got shape {arr.shape}")
    return arr


class _Model(LeafSystem, abc.ABC):
    """A model with state x, ODE `rhs(t, x, u, **params)` and the state as output."""

    state_size = 0

    def _setup(self, x0: Any, params: dict, input_port: bool) -> None:
        for name, value in params.items():
            self.declare_dynamic_parameter(name, value)
        self._has_input = bool(input_port)
        if input_port:
            self.declare_input_port("u")
        x0 = _initial(f"{type(self).__name__} '{self.name}'", x0, self.state_size)
        self.declare_continuous_state(default_value=x0, ode=self._ode, requires_inputs=self._has_input)

    def _ode(self, time, state, *inputs, **params):
        u = inputs[0] if self._has_input else None
        return self.rhs(time, state.continuous_state, u, **params)

    @abc.abstractmethod
    def rhs(self, time, x, u, **params):
        """dx/dt at (time, x) with input u (None without an input port)."""


@block_info(
    category="plants",
    summary="Damped pendulum driven by a torque; state [theta, omega].",
    description=(
        "m L^2 theta'' = -m g L sin(theta) - d theta' + u, with theta = 0 hanging straight down and "
        "positive theta counter-clockwise; omega = theta'. u is the torque at the pivot, read from the input "
        "'u' when input_port=True (otherwise 0). Output 'x' is the state [theta, omega], or theta alone "
        "(output 'theta') with full_state_output=False. All physical parameters are dynamic."
    ),
    parameters={
        "x0": ParamDoc("Initial state [theta, omega].", unit="rad, rad/s"),
        "m": ParamDoc("Bob mass.", unit="kg"),
        "L": ParamDoc("Rod length (massless rod).", unit="m"),
        "d": ParamDoc("Viscous damping at the pivot.", unit="N m s/rad"),
        "g": ParamDoc("Gravitational acceleration.", unit="m/s^2"),
        "input_port": "Declare the torque input 'u'.",
        "full_state_output": "Output the full state 'x'; False outputs the angle 'theta' only.",
    },
    inputs=[PortDoc("u", "Torque at the pivot, N m (with input_port=True).", shape="scalar")],
    outputs=[PortDoc("x", "State [theta, omega].", shape="(2,)"),
             PortDoc("theta", "Angle theta, rad (with full_state_output=False).", shape="scalar")],
    example="Pendulum(x0=(0.5, 0.0), L=2.0, d=0.1, input_port=True)",
)
class Pendulum(_Model):
    """Damped pendulum, state `[theta, omega]`, theta = 0 hanging down.

    `m L^2 theta'' = -m g L sin(theta) - d theta' + u`, u a torque (input
    `u` when `input_port=True`). Output: the state, or theta alone with
    `full_state_output=False`.
    """

    state_size = 2

    def __init__(self, x0=(1.0, 0.0), m: float = 1.0, L: float = 1.0, d: float = 0.0, g: float = 9.81,
                 input_port: bool = False, full_state_output: bool = True, **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(m=m, L=L, d=d, g=g), input_port)
        if full_state_output:
            self.declare_continuous_state_output(name="x")
        else:
            self.declare_output_port(lambda t, s, *u, **p: s.continuous_state[0], name="theta",
                                     requires_inputs=False)

    def rhs(self, time, x, u, m, L, d, g):
        theta, omega = x[0], x[1]
        torque = 0.0 if u is None else jnp.reshape(u, ())
        return jnp.stack([omega, (-m * g * L * jnp.sin(theta) - d * omega + torque) / (m * L ** 2)])


@block_info(
    category="plants",
    summary="Van der Pol oscillator; state [x, y].",
    description=(
        "x' = y, y' = mu (1 - x^2) y - x + u. mu > 0 gives a stable limit cycle, stiff for large mu. u is "
        "an additive forcing read from the input 'u' when input_port=True (otherwise 0). Output: the state."
    ),
    parameters={
        "mu": "Nonlinear damping (dimensionless).",
        "x0": "Initial state [x, y].",
        "input_port": "Declare the forcing input 'u'.",
    },
    inputs=[PortDoc("u", "Forcing added to y' (with input_port=True).", shape="scalar")],
    outputs=[PortDoc("x", "State [x, y].", shape="(2,)")],
    example="VanDerPol(mu=2.0)",
)
class VanDerPol(_Model):
    """Van der Pol oscillator: `x' = y`, `y' = mu (1 - x^2) y - x + u`."""

    state_size = 2

    def __init__(self, mu: float = 1.0, x0=(0.0, 2.0), input_port: bool = False, **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(mu=mu), input_port)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, mu):
        forcing = 0.0 if u is None else jnp.reshape(u, ())
        return jnp.stack([x[1], mu * (1 - x[0] ** 2) * x[1] - x[0] + forcing])


@block_info(
    category="plants",
    summary="Ball bouncing on the ground with restitution e; state [height, velocity].",
    description=(
        "Between bounces h' = v, v' = -g (h up, h = 0 the ground). When h crosses zero downwards the "
        "velocity becomes -e v, located as a zero-crossing event ('bounce'). With e < 1 the bounces "
        "accumulate (Zeno) at a finite time: end the run before it. No input (an autonomous plant)."
    ),
    parameters={
        "g": ParamDoc("Gravitational acceleration.", unit="m/s^2"),
        "e": ParamDoc("Coefficient of restitution, 0 <= e <= 1 (dimensionless)."),
        "x0": ParamDoc("Initial state [height, velocity].", unit="m, m/s"),
    },
    outputs=[PortDoc("state", "State [height, velocity].", shape="(2,)")],
    example="BouncingBall(e=0.9, x0=(2.0, 0.0))",
)
class BouncingBall(_Model):
    """A ball `[height, velocity]` falling under gravity g, bouncing with restitution e.

    Between bounces `h' = v`, `v' = -g`; when h crosses zero downwards the
    velocity becomes `-e v` (an event located by bisection). With e < 1 the
    bounces accumulate (Zeno) at a finite time: end the run before it.
    """

    state_size = 2

    def __init__(self, g: float = 9.81, e: float = 0.8, x0=(5.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(g=g, e=e), False)
        self.declare_continuous_state_output(name="state")
        self.declare_zero_crossing(self._height, self._bounce, direction="positive_then_non_positive",
                                   name="bounce")

    def rhs(self, time, x, u, g, e):
        return jnp.stack([x[1], -g * jnp.ones_like(x[0])])

    def _height(self, time, state, **params):
        return state.continuous_state[0]

    def _bounce(self, time, state, **params):
        v = state.continuous_state[1]
        return state.with_continuous_state(jnp.stack([jnp.zeros_like(v), -params["e"] * v]))


@block_info(
    category="plants",
    summary="Lotka-Volterra predator-prey model; state [prey, predators].",
    description=(
        "x' = alpha x - beta x y, y' = delta x y - gamma y, x the prey and y the predator population. "
        "Orbits are closed around (gamma / delta, alpha / beta). No input."
    ),
    parameters={
        "alpha": ParamDoc("Prey birth rate.", unit="1/time"),
        "beta": ParamDoc("Predation rate.", unit="1/(population time)"),
        "delta": ParamDoc("Predator growth per prey eaten.", unit="1/(population time)"),
        "gamma": ParamDoc("Predator death rate.", unit="1/time"),
        "x0": "Initial populations [prey, predators].",
    },
    outputs=[PortDoc("x", "State [prey, predators].", shape="(2,)")],
    example="LotkaVolterra(alpha=1.0, x0=(5.0, 2.0))",
)
class LotkaVolterra(_Model):
    """Predator-prey: `x' = alpha x - beta x y`, `y' = delta x y - gamma y` (x prey, y predators)."""

    state_size = 2

    def __init__(self, alpha: float = 1.1, beta: float = 0.4, delta: float = 0.1, gamma: float = 0.4,
                 x0=(10.0, 10.0), **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(alpha=alpha, beta=beta, delta=delta, gamma=gamma), False)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, alpha, beta, delta, gamma):
        prey, pred = x[0], x[1]
        return jnp.stack([alpha * prey - beta * prey * pred, delta * prey * pred - gamma * pred])


@block_info(
    category="plants",
    summary="FitzHugh-Nagumo neuron model; state [v, w].",
    description=(
        "v' = v - v^3/3 - w + I, w' = (v + a - b w) / tau, v the membrane potential and w the recovery "
        "variable (dimensionless). I = I_ext plus the input 'u' when input_port=True. Output: the state."
    ),
    parameters={
        "a": "Recovery offset (dimensionless).",
        "b": "Recovery feedback (dimensionless).",
        "tau": "Recovery time scale (dimensionless time).",
        "I_ext": "Constant external current (dimensionless).",
        "x0": "Initial state [v, w].",
        "input_port": "Declare the current input 'u', added to I_ext.",
    },
    inputs=[PortDoc("u", "Extra stimulus current (with input_port=True).", shape="scalar")],
    outputs=[PortDoc("x", "State [v, w].", shape="(2,)")],
    example="FitzHughNagumo(I_ext=0.5)",
)
class FitzHughNagumo(_Model):
    """FitzHugh-Nagumo neuron: `v' = v - v^3/3 - w + I`, `w' = (v + a - b w) / tau`.

    I is `I_ext`, plus the input `u` when `input_port=True`.
    """

    state_size = 2

    def __init__(self, a: float = 0.7, b: float = 0.8, tau: float = 12.5, I_ext: float = 0.5, x0=(-1.0, 1.0),
                 input_port: bool = False, **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(a=a, b=b, tau=tau, I_ext=I_ext), input_port)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, a, b, tau, I_ext):
        v, w = x[0], x[1]
        current = I_ext + (0.0 if u is None else jnp.reshape(u, ()))
        return jnp.stack([v - v ** 3 / 3 - w + current, (v + a - b * w) / tau])


@block_info(
    category="plants",
    summary="Lorenz system (chaotic for the default parameters); state [x, y, z].",
    description="x' = sigma (y - x), y' = x (rho - z) - y, z' = x y - beta z. No input.",
    parameters={
        "sigma": "Prandtl number (dimensionless).",
        "rho": "Rayleigh number (dimensionless).",
        "beta": "Geometric factor (dimensionless).",
        "x0": "Initial state [x, y, z].",
    },
    outputs=[PortDoc("x", "State [x, y, z].", shape="(3,)")],
    example="Lorenz(rho=28.0)",
)
class Lorenz(_Model):
    """Lorenz system: `x' = sigma (y - x)`, `y' = x (rho - z) - y`, `z' = x y - beta z`."""

    state_size = 3

    def __init__(self, sigma: float = 10.0, rho: float = 28.0, beta: float = 8.0 / 3.0, x0=(1.0, 1.0, 1.0),
                 **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(sigma=sigma, rho=rho, beta=beta), False)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, sigma, rho, beta):
        return jnp.stack([sigma * (x[1] - x[0]), x[0] * (rho - x[2]) - x[1], x[0] * x[1] - beta * x[2]])


@block_info(
    category="plants",
    summary="Cart with an inverted pendulum, driven by a force on the cart; state [x, theta, x', theta'].",
    description=(
        "theta = 0 is the pole upright, positive theta tilts it towards +x; x is the cart position. The pole "
        "is a point mass m_p at distance L from the pivot on a massless rod, the cart has mass m_c, no "
        "friction. With D = m_c + m_p sin^2(theta): x'' = (F + m_p sin(theta) (L theta'^2 - g cos(theta))) / D, "
        "theta'' = ((m_c + m_p) g sin(theta) - F cos(theta) - m_p L theta'^2 sin(theta) cos(theta)) / (L D)."
    ),
    parameters={
        "m_c": ParamDoc("Cart mass.", unit="kg"),
        "m_p": ParamDoc("Pole (point) mass.", unit="kg"),
        "L": ParamDoc("Pivot to pole mass distance.", unit="m"),
        "g": ParamDoc("Gravitational acceleration.", unit="m/s^2"),
        "x0": ParamDoc("Initial state [x, theta, x', theta'].", unit="m, rad, m/s, rad/s"),
    },
    inputs=[PortDoc("u", "Horizontal force F on the cart, N.", shape="scalar")],
    outputs=[PortDoc("x", "State [x, theta, x', theta'].", shape="(4,)")],
    example="CartPole(x0=(0.0, 0.1, 0.0, 0.0))",
)
class CartPole(_Model):
    """Cart with an inverted pendulum: state `[x, theta, x', theta']`, input the force on the cart.

    Convention: theta = 0 is the pole **upright**, positive theta tilts the
    pole towards +x; x is the cart position. The pole is a point mass `m_p`
    at distance `L` from the pivot on a massless rod; the cart has mass `m_c`;
    no friction. With `D = m_c + m_p sin^2(theta)`:

    - `x''     = (F + m_p sin(theta) (L theta'^2 - g cos(theta))) / D`
    - `theta'' = ((m_c + m_p) g sin(theta) - F cos(theta) - m_p L theta'^2 sin(theta) cos(theta)) / (L D)`
    """

    state_size = 4

    def __init__(self, m_c: float = 1.0, m_p: float = 0.1, L: float = 0.5, g: float = 9.81,
                 x0=(0.0, 0.0, 0.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(m_c=m_c, m_p=m_p, L=L, g=g), True)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, m_c, m_p, L, g):
        th, xd, thd = x[1], x[2], x[3]
        F = jnp.reshape(u, ())
        s, c = jnp.sin(th), jnp.cos(th)
        D = m_c + m_p * s ** 2
        xdd = (F + m_p * s * (L * thd ** 2 - g * c)) / D
        thdd = ((m_c + m_p) * g * s - F * c - m_p * L * thd ** 2 * s * c) / (L * D)
        return jnp.stack([xd, thd, xdd, thdd])


@block_info(
    category="plants",
    summary="Quadrotor in the vertical plane, driven by two rotor thrusts; state [x, y, theta, x', y', theta'].",
    description=(
        "y points up, theta is the roll angle (counter-clockwise); rotor 1 sits at +r along the body axis "
        "and rotor 2 at -r. m x'' = -(u1 + u2) sin(theta), m y'' = (u1 + u2) cos(theta) - m g, "
        "I_B theta'' = r (u1 - u2). Hover: u1 = u2 = m g / 2."
    ),
    parameters={
        "m": ParamDoc("Mass.", unit="kg"),
        "I_B": ParamDoc("Moment of inertia about the body axis.", unit="kg m^2"),
        "r": ParamDoc("Distance of each rotor from the centre.", unit="m"),
        "g": ParamDoc("Gravitational acceleration.", unit="m/s^2"),
        "x0": ParamDoc("Initial state [x, y, theta, x', y', theta'].", unit="m, m, rad, m/s, m/s, rad/s"),
    },
    inputs=[PortDoc("u", "Rotor thrusts [u1, u2], N.", shape="(2,)")],
    outputs=[PortDoc("x", "State [x, y, theta, x', y', theta'].", shape="(6,)")],
    example="PlanarQuadrotor(m=0.5)",
)
class PlanarQuadrotor(_Model):
    """Quadrotor in the vertical plane: state `[x, y, theta, x', y', theta']`, input thrusts `[u1, u2]`.

    y points up, theta is the roll angle (counter-clockwise), rotor 1 sits at
    +r along the body axis and rotor 2 at -r:
    `m x'' = -(u1 + u2) sin(theta)`, `m y'' = (u1 + u2) cos(theta) - m g`,
    `I theta'' = r (u1 - u2)`. Hover: `u1 = u2 = m g / 2`.
    """

    state_size = 6

    def __init__(self, m: float = 0.486, I_B: float = 0.00383, r: float = 0.25, g: float = 9.81,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(m=m, I_B=I_B, r=r, g=g), True)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, m, I_B, r, g):
        th = x[2]
        u = jnp.reshape(u, (2,))
        thrust = u[0] + u[1]
        return jnp.stack([x[3], x[4], x[5], -thrust * jnp.sin(th) / m, thrust * jnp.cos(th) / m - g,
                          r * (u[0] - u[1]) / I_B])


@block_info(
    category="plants",
    summary="Two-link arm actuated at the elbow (acrobot); state [q1, q2, q1', q2'].",
    description=(
        "q1 is the shoulder angle from hanging straight down, q2 the elbow angle relative to the first link "
        "(Spong's convention). M(q) q'' + C(q, q') q' = tau_g(q) + [0, u] - [b1 q1', b2 q2'], with "
        "M11 = J1 + J2 + m2 l1^2 + 2 h cos(q2), M12 = J2 + h cos(q2), M22 = J2, h = m2 l1 lc2, "
        "J1 = I1 + m1 lc1^2, J2 = I2 + m2 lc2^2, tau_g = [-m1 g lc1 sin(q1) - m2 g (l1 sin(q1) + lc2 sin(q1 + q2)), "
        "-m2 g lc2 sin(q1 + q2)]."
    ),
    parameters={
        "m1": ParamDoc("Mass of link 1.", unit="kg"),
        "m2": ParamDoc("Mass of link 2.", unit="kg"),
        "l1": ParamDoc("Length of link 1.", unit="m"),
        "lc1": ParamDoc("Shoulder to centre of mass of link 1.", unit="m"),
        "lc2": ParamDoc("Elbow to centre of mass of link 2.", unit="m"),
        "I1": ParamDoc("Inertia of link 1 about its centre of mass.", unit="kg m^2"),
        "I2": ParamDoc("Inertia of link 2 about its centre of mass.", unit="kg m^2"),
        "b1": ParamDoc("Viscous damping at the shoulder.", unit="N m s/rad"),
        "b2": ParamDoc("Viscous damping at the elbow.", unit="N m s/rad"),
        "g": ParamDoc("Gravitational acceleration.", unit="m/s^2"),
        "x0": ParamDoc("Initial state [q1, q2, q1', q2'].", unit="rad, rad, rad/s, rad/s"),
    },
    inputs=[PortDoc("u", "Elbow torque, N m.", shape="scalar")],
    outputs=[PortDoc("x", "State [q1, q2, q1', q2'].", shape="(4,)")],
    example="Acrobot(b1=0.1, b2=0.1)",
)
class Acrobot(_Model):
    """Two-link arm actuated at the elbow: state `[q1, q2, q1', q2']`, input the elbow torque.

    q1 is the shoulder angle from hanging straight down, q2 the elbow angle
    relative to the first link (Spong's convention). `lc*` are the distances
    of the links' centres of mass from their joints, `I*` the links' inertias
    about their centres of mass, `b*` viscous joint damping.
    `M(q) q'' + C(q, q') q' = tau_g(q) + [0, u] - b q'`.
    """

    state_size = 4

    def __init__(self, m1: float = 1.0, m2: float = 1.0, l1: float = 1.0, lc1: float = 0.5, lc2: float = 1.0,
                 I1: float = 0.083, I2: float = 0.33, b1: float = 0.0, b2: float = 0.0, g: float = 9.81,
                 x0=(0.0, 0.0, 0.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(m1=m1, m2=m2, l1=l1, lc1=lc1, lc2=lc2, I1=I1, I2=I2, b1=b1, b2=b2, g=g), True)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, m1, m2, l1, lc1, lc2, I1, I2, b1, b2, g):
        q1, q2, qd1, qd2 = x[0], x[1], x[2], x[3]
        J1, J2 = I1 + m1 * lc1 ** 2, I2 + m2 * lc2 ** 2  # inertias about the joints
        c2, s2 = jnp.cos(q2), jnp.sin(q2)
        h = m2 * l1 * lc2
        M = jnp.array([[J1 + J2 + m2 * l1 ** 2 + 2 * h * c2, J2 + h * c2], [J2 + h * c2, J2]])
        bias = jnp.stack([-2 * h * s2 * qd1 * qd2 - h * s2 * qd2 ** 2, h * s2 * qd1 ** 2])
        s1, s12 = jnp.sin(q1), jnp.sin(q1 + q2)
        tau_g = jnp.stack([-m1 * g * lc1 * s1 - m2 * g * (l1 * s1 + lc2 * s12), -m2 * g * lc2 * s12])
        tau = jnp.stack([0.0, jnp.reshape(u, ())]) - jnp.stack([b1 * qd1, b2 * qd2])
        qdd = jnp.linalg.solve(M, tau_g + tau - bias)
        return jnp.stack([qd1, qd2, qdd[0], qdd[1]])


@block_info(
    category="plants",
    summary="Restricted three-body problem (Earth-Moon, rotating frame); state [x, y, x', y'].",
    description=(
        "x'' = x + 2 y' - mu' (x + mu) / D1 - mu (x - mu') / D2, y'' = y - 2 x' - mu' y / D1 - mu y / D2, "
        "mu' = 1 - mu, D1 = ((x + mu)^2 + y^2)^(3/2), D2 = ((x - mu')^2 + y^2)^(3/2), in units where the "
        "Earth-Moon distance, the total mass and the angular rate are 1. The default start is Arenstorf's "
        "periodic orbit, of period ArenstorfOrbit.PERIOD (Hairer, Norsett and Wanner, Solving ODEs I, II.0). "
        "No input."
    ),
    parameters={
        "mu": "Moon mass over the total mass (dimensionless).",
        "x0": "Initial state [x, y, x', y'] (normalised units).",
    },
    outputs=[PortDoc("x", "State [x, y, x', y'].", shape="(4,)")],
    example="ArenstorfOrbit()",
)
class ArenstorfOrbit(_Model):
    """Restricted three-body problem (Earth-Moon, rotating frame): state `[x, y, x', y']`.

    `x'' = x + 2 y' - mu' (x + mu) / D1 - mu (x - mu') / D2`,
    `y'' = y - 2 x' - mu' y / D1 - mu y / D2`, with `mu' = 1 - mu`,
    `D1 = ((x + mu)^2 + y^2)^(3/2)`, `D2 = ((x - mu')^2 + y^2)^(3/2)`.
    The default start is Arenstorf's periodic orbit, of period `PERIOD`
    (Hairer, Norsett and Wanner, Solving ODEs I, II.0).
    """

    state_size = 4
    PERIOD = 17.0652165601579625588917206249

    def __init__(self, mu: float = 0.012277471, x0=(0.994, 0.0, 0.0, -2.00158510637908252240537862224),
                 **kwargs):
        super().__init__(**kwargs)
        self._setup(x0, dict(mu=mu), False)
        self.declare_continuous_state_output(name="x")

    def rhs(self, time, x, u, mu):
        px, py, vx, vy = x[0], x[1], x[2], x[3]
        mu_p = 1.0 - mu
        d1 = ((px + mu) ** 2 + py ** 2) ** 1.5
        d2 = ((px - mu_p) ** 2 + py ** 2) ** 1.5
        ax = px + 2 * vy - mu_p * (px + mu) / d1 - mu * (px - mu_p) / d2
        ay = py - 2 * vx - mu_p * py / d1 - mu * py / d2
        return jnp.stack([vx, vy, ax, ay])
