"""Physical component models: a Shepherd-type battery cell."""

from __future__ import annotations

import jax.numpy as jnp

from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info

__all__ = ["BatteryCell"]


@block_info(
    category="physics",
    summary="Battery cell (Shepherd / Tremblay model): current in, terminal voltage and state of charge out.",
    description=(
        "States: extracted charge it (Ah) and the low-pass filtered current i* (A, time constant tau). "
        "With i > 0 discharging: it' = i / 3600, i*' = (i - i*) / tau, SOC = 1 - it / Q and, while "
        "discharging (i* >= 0), V = E0 - R i - K Q / (Q - it) (it + i*) + A exp(-B it); while charging "
        "(i* < 0) the polarisation term on i* is K Q / (it + 0.1 Q) i* instead (Tremblay and Dessaint, 2009). "
        "The voltage is continuous across the switch because that term is zero at i* = 0."
    ),
    parameters={
        "E0": ParamDoc("Constant voltage.", unit="V"),
        "K": ParamDoc("Polarisation constant.", unit="V/Ah"),
        "Q": ParamDoc("Capacity.", unit="Ah"),
        "R": ParamDoc("Internal resistance.", unit="Ohm"),
        "tau": ParamDoc("Time constant of the filtered current i*.", unit="s"),
        "A": ParamDoc("Amplitude of the exponential zone.", unit="V"),
        "B": ParamDoc("Inverse time constant of the exponential zone.", unit="1/Ah"),
        "initial_SOC": "State of charge at t0, in [0, 1].",
    },
    inputs=[PortDoc("in_0", "Current i (A), positive when discharging.", shape="()")],
    outputs=[PortDoc("out_0", "Terminal voltage V (V).", shape="()"),
             PortDoc("out_1", "State of charge SOC (1 = full).", shape="()")],
    example="BatteryCell(Q=2.3, initial_SOC=0.9)",
)
class BatteryCell(LeafSystem):
    def __init__(self, E0: float = 3.366, K: float = 0.0076, Q: float = 2.3, R: float = 0.01, tau: float = 30.0,
                 A: float = 0.26422, B: float = 26.5487, initial_SOC: float = 1.0, **kwargs):
        super().__init__(**kwargs)
        label = f"BatteryCell '{self.name}'"
        for name, value in (("Q", Q), ("tau", tau)):
            if not float(value) > 0:
                raise ParameterError(f"{label}: {name}={value} must be positive")
        if not 0.0 <= float(initial_SOC) <= 1.0:
            raise ParameterError(f"{label}: initial_SOC={initial_SOC} must be in [0, 1]")
        for name, value in (("E0", E0), ("K", K), ("Q", Q), ("R", R), ("tau", tau), ("A", A), ("B", B)):
            self.declare_dynamic_parameter(name, float(value))
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.array([(1.0 - float(initial_SOC)) * float(Q), 0.0]),
                                      ode=self._ode)
        self.declare_output_port(self._voltage, requires_inputs=True)
        self.declare_output_port(lambda t, s, i, **p: 1.0 - s.continuous_state[0] / p["Q"], requires_inputs=False)

    def _ode(self, time, state, current, **params):
        i_star = state.continuous_state[1]
        return jnp.stack([current / 3600.0, (current - i_star) / params["tau"]])

    def _voltage(self, time, state, current, **params):
        it, i_star = state.continuous_state[0], state.continuous_state[1]
        E0, K, Q, R, A, B = (params[k] for k in ("E0", "K", "Q", "R", "A", "B"))
        polarisation = jnp.where(i_star >= 0, K * Q / (Q - it), K * Q / (it + 0.1 * Q)) * i_star
        return E0 - R * current - polarisation - K * Q / (Q - it) * it + A * jnp.exp(-B * it)
