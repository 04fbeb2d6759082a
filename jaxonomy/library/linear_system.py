"""Linear time-invariant blocks: state space, transfer functions, PID, derivative.

Continuous blocks integrate `x' = A x + B u`, `y = C x + D u`. Discrete blocks
update `x[k+1] = A x[k] + B u[k]` every `dt` and hold `y[k] = C x[k] + D u[k]`
over `[t_k, t_k + dt)`, which matches `scipy.signal.dlsim` from the first
sample.

Shapes: `A` is (n, n), `B` (n, m), `C` (p, n), `D` (p, m). A scalar or 1-D
argument is promoted (`B` of length n is a column, `C` of length n a row), so
`LTISystem(-1.0, 1.0, 1.0, 0.0)` is a first-order lag. The input may be a
scalar when m == 1; the output is a scalar when `C` is given as a scalar or a
1-D row, a vector of length p otherwise.
"""

from __future__ import annotations

import abc
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..framework.errors import block_label as _label
from ..framework.errors import ParameterError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info
from ..framework.parameters import Parameter
# Re-exported for Jaxonomy 3.1, where these lived in the library. Analysis imports no library module
# at import time (only `LinearizedSystem.to_lti`, when called, builds an LTI block).
from ..analysis import (
    FrequencyResponse,
    LinearizedSystem,
    OperatingPoint,
    bode_data,
    discretize,
    findop,
    frequency_response,
    impulse_response,
    linearize,
    linearize_to_lti,
    margins,
    nyquist_data,
    pole_zero_map,
    step_response,
)
from ..analysis.state_space import state_space_matrices

__all__ = [
    "LTISystemBase",
    "LTISystem",
    "TransferFunction",
    "PID",
    "PIDContinuous",
    "Derivative",
    "LTISystemDiscrete",
    "TransferFunctionDiscrete",
    "state_space_matrices",
    # The linearisation workflow, re-exported from jaxonomy.analysis (API: jaxonomy.library namespace).
    "linearize",
    "linearize_to_lti",
    "LinearizedSystem",
    "OperatingPoint",
    "findop",
    "discretize",
    "frequency_response",
    "FrequencyResponse",
    "bode_data",
    "nyquist_data",
    "pole_zero_map",
    "step_response",
    "impulse_response",
    "margins",
]


class _LTIShapes:
    """Sizes and input/output conventions shared by the continuous and discrete blocks."""

    def _setup_shapes(self, A, B, C, D, scalar_output: bool) -> None:
        self.n, self.m, self.p = A.shape[0], B.shape[1], C.shape[0]
        self._scalar_output = bool(scalar_output and self.p == 1)
        self._has_feedthrough = bool(np.any(D != 0))

    @property
    def is_feedthrough(self) -> bool:
        """True when y depends on u directly (D has a non-zero entry at construction), as Jaxonomy 3.1."""
        return self._has_feedthrough

    def _input_vector(self, u):
        u = jnp.asarray(u)
        if u.size != self.m:
            raise ParameterError(
                f"{_label(self)}: the input has shape {u.shape} ({u.size} values), but B has {self.m} column(s)"
            )
        return jnp.reshape(u, (self.m,))

    def default_input_value(self, k: int):
        """Zeros shaped like input k (used where an unconnected input needs a value, as in linearize)."""
        if k == 0 and self.m > 1:
            return jnp.zeros((self.m,))
        return jnp.zeros(())

    def _shape_output(self, y):
        return y[0] if self._scalar_output else y

    def _initial_state(self, initialize_states) -> np.ndarray:
        if initialize_states is None:
            return np.zeros(self.n)
        x0 = np.asarray(initialize_states, dtype=float)
        if x0.size == 1 and self.n > 1:
            x0 = np.full(self.n, float(x0.reshape(())))
        if x0.size != self.n:
            raise ParameterError(
                f"{_label(self)}: initialize_states has {x0.size} value(s), but the system has {self.n} state(s)"
            )
        return x0.reshape(self.n)


class _StateSpaceMembers:
    """Jaxonomy 3.1's read-only members of the state-space blocks: the matrices as
    they are now (the block's defaults, after `with_parameter`), the sizes `n`,
    `m`, `p` (set in `_setup_shapes`), `is_feedthrough` (`_LTIShapes`) and `ss`, a python-control
    `StateSpace` (discrete with `dt` for the discrete block)."""

    A = property(lambda self: np.asarray(self.get_parameter("A")))
    B = property(lambda self: np.asarray(self.get_parameter("B")))
    C = property(lambda self: np.asarray(self.get_parameter("C")))
    D = property(lambda self: np.asarray(self.get_parameter("D")))

    @property
    def ss(self):
        import control

        return control.ss(self.A, self.B, self.C, self.D, getattr(self, "dt", 0))


class LTISystemBase(LeafSystem, _LTIShapes, abc.ABC):
    """Continuous LTI block; subclasses say where (A, B, C, D) come from.

    `_matrices(params)` returns the four matrices from the block's dynamic
    parameters (traceable), so gains that are parameters stay differentiable.
    """

    def _declare_lti(self, A, B, C, D, initialize_states, scalar_output: bool) -> None:
        self._setup_shapes(A, B, C, D, scalar_output)
        x0 = self._initial_state(initialize_states)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x0, dtype=jnp.float64), ode=self._ode)
        self.declare_output_port(self._output, requires_inputs=self._has_feedthrough)

    @abc.abstractmethod
    def _matrices(self, params: dict) -> tuple:
        """(A, B, C, D) for these parameter values."""

    def _ode(self, time, state, u, **params):
        A, B, _, _ = self._matrices(params)
        return A @ state.continuous_state + B @ self._input_vector(u)

    def _output(self, time, state, *inputs, **params):
        _, _, C, D = self._matrices(params)
        y = C @ state.continuous_state
        if self._has_feedthrough:
            y = y + D @ self._input_vector(inputs[0])
        return self._shape_output(y)


_MATRIX_DOCS = {
    "A": ParamDoc("State matrix, (n, n); a scalar for n = 1.", type="array"),
    "B": ParamDoc("Input matrix, (n, m); a 1-D array of length n is a column (scalar input).", type="array"),
    "C": ParamDoc("Output matrix, (p, n); a 1-D array of length n is a row (scalar output).", type="array"),
    "D": ParamDoc("Feedthrough matrix, (p, m); all zeros means no direct feedthrough.", type="array"),
}


@block_info(
    category="control",
    summary="Continuous state-space system x' = Ax + Bu, y = Cx + Du.",
    description=(
        "A linear time-invariant system in state-space form. A, B, C and D are dynamic parameters, so they can "
        "be changed in a context, differentiated and batched without recompiling. The output depends directly "
        "on the input (feedthrough) only when D has a non-zero entry at construction."
    ),
    parameters={**_MATRIX_DOCS, "initialize_states": ParamDoc("Initial state x(0), length n; zeros by default.",
                                                              type="array")},
    inputs=[PortDoc("in_0", "Input u.", shape="(m,), or scalar when m = 1")],
    outputs=[PortDoc("out_0", "Output y.", shape="(p,), or scalar when C is a row")],
    example="LTISystem(A=[[0.0, 1.0], [-1.0, -0.5]], B=[[0.0], [1.0]], C=[[1.0, 0.0]], D=[[0.0]])",
    example_args={"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]},
)
class LTISystem(_StateSpaceMembers, LTISystemBase):
    def __init__(self, A, B, C, D, initialize_states=None, **kwargs):
        super().__init__(**kwargs)
        scalar_output = np.ndim(C) < 2
        A, B, C, D = state_space_matrices(_label(self), A, B, C, D)
        for name, value in zip("ABCD", (A, B, C, D)):
            self.declare_dynamic_parameter(name, value)
        self._declare_lti(A, B, C, D, initialize_states, scalar_output)

    def _matrices(self, params):
        return params["A"], params["B"], params["C"], params["D"]


def transfer_function_to_state_space(block: str, num: Any, den: Any) -> tuple[np.ndarray, ...]:
    """Controllable canonical (A, B, C, D) of a SISO num/den (descending powers), as scipy.signal.tf2ss."""
    import scipy.signal

    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if num.ndim != 1 or den.ndim != 1:
        raise ParameterError(f"{block}: num and den must be 1-D coefficient lists (SISO), got shapes "
                             f"{num.shape} and {den.shape}")
    den = np.trim_zeros(den, "f")
    if den.size == 0:
        raise ParameterError(f"{block}: den is all zeros; give the denominator coefficients, highest power first")
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    if num.size > den.size:
        raise ParameterError(
            f"{block}: the transfer function is improper (num has degree {num.size - 1}, den degree "
            f"{den.size - 1}); add poles or use Derivative for a filtered derivative"
        )
    if den.size == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])
    A, B, C, D = scipy.signal.tf2ss(num, den)
    return A, B, C, D


@block_info(
    category="control",
    summary="Continuous SISO transfer function num(s)/den(s).",
    description=(
        "A proper rational transfer function, realised in controllable canonical form (as scipy.signal.tf2ss). "
        "Coefficients are in descending powers of s: num=[1], den=[1, 2, 1] is 1/(s^2 + 2s + 1). The "
        "coefficients are static; the state starts at zero."
    ),
    parameters={
        "num": ParamDoc("Numerator coefficients, highest power of s first.", type="array"),
        "den": ParamDoc("Denominator coefficients, highest power of s first; degree >= that of num.", type="array"),
    },
    inputs=[PortDoc("in_0", "Input u (scalar).", shape="()")],
    outputs=[PortDoc("out_0", "Output y (scalar).", shape="()")],
    example="TransferFunction(num=[1.0], den=[1.0, 2.0, 1.0])",
    example_args={"num": [1.0], "den": [1.0, 1.0]},
)
class TransferFunction(LTISystemBase):
    def __init__(self, num, den, **kwargs):
        super().__init__(**kwargs)
        self.declare_static_parameter("num", np.asarray(num, dtype=float))
        self.declare_static_parameter("den", np.asarray(den, dtype=float))
        A, B, C, D = transfer_function_to_state_space(_label(self), num, den)
        self.A, self.B, self.C, self.D = A, B, C, D
        self._declare_lti(A, B, C, D, None, scalar_output=True)

    def _matrices(self, params):
        return tuple(jnp.asarray(M) for M in (self.A, self.B, self.C, self.D))


def pid_state_space(kp, ki, kd, n) -> tuple:
    """(A, B, C, D) of kp + ki/s + kd*n*s/(s + n), traceable in the gains."""
    xp = jnp if any(not isinstance(v, (int, float, np.ndarray, np.generic)) for v in (kp, ki, kd, n)) else np
    A = xp.array([[0.0, 1.0], [0.0, -n]])
    B = xp.array([[0.0], [1.0]])
    C = xp.array([[ki * n, kp * n + ki - (kp + kd * n) * n]])
    D = xp.array([[kp + kd * n]])
    return A, B, C, D


@block_info(
    category="control",
    summary="Continuous PID controller kp + ki/s + kd*n*s/(s+n), input e, output u.",
    description=(
        "Parallel PID with a first-order filter on the derivative, realised as a 2-state LTI system with "
        "A=[[0,1],[0,-n]], B=[[0],[1]], C=[[ki n, kp n + ki - (kp + kd n) n]], D=[[kp + kd n]]. The input is "
        "the error e = r - y, the output the control u; it has direct feedthrough. The gains are dynamic "
        "parameters (differentiable, changeable without recompiling). With enable_external_initial_state a "
        "second input sets the integral's initial value at the start time."
    ),
    parameters={
        "kp": ParamDoc("Proportional gain."),
        "ki": ParamDoc("Integral gain.", unit="1/s"),
        "kd": ParamDoc("Derivative gain.", unit="s"),
        "n": ParamDoc("Derivative filter coefficient (bandwidth of the derivative filter); must be > 0 "
                      "(0 is allowed with kd = 0: a PI controller).", unit="rad/s"),
        "initial_state": ParamDoc("Initial value of the integral of e, so u starts with ki * initial_state."),
        "enable_external_initial_state": ParamDoc(
            "Add input 'initial_state' whose value at the start time replaces initial_state.", type="bool"),
    },
    inputs=[PortDoc("in_0", "Error e.", shape="()"),
            PortDoc("initial_state", "Initial integral value (only with enable_external_initial_state).")],
    outputs=[PortDoc("out_0", "Control u.", shape="()")],
    example="PID(kp=2.0, ki=1.0, kd=0.1, n=100.0)",
)
class PID(LTISystemBase):
    def __init__(self, kp=1.0, ki=1.0, kd=1.0, n=100.0, initial_state=0.0, enable_external_initial_state=False,
                 **kwargs):
        super().__init__(**kwargs)
        # n = 0 with kd = 0 is a plain PI (Jaxonomy 3.1 allows it): then x2 is the integral of e.
        if not (float(n) > 0 or (float(n) == 0 and float(kd) == 0)):
            raise ParameterError(f"{_label(self)}: n={n!r} must be positive (it is the derivative filter "
                                 "bandwidth); use a large n such as 100 for a nearly ideal derivative "
                                 "(n=0 is allowed only with kd=0, a PI controller)")
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd), ("n", n), ("initial_state", initial_state)):
            # A Parameter is kept (re-read by each create_context); the gains only enter the matrices.
            self.declare_dynamic_parameter(name, value if isinstance(value, Parameter) and name != "n"
                                           and name != "initial_state" else float(value), dtype=jnp.float64)
        self.declare_static_parameter("enable_external_initial_state", bool(enable_external_initial_state))
        A, B, C, D = pid_state_space(float(kp), float(ki), float(kd), float(n))
        self._external_ic = bool(enable_external_initial_state)
        # The initial integral value enters as a state offset: n x1 + x2 is the integral of e.
        if self._external_ic:
            x0 = np.zeros(2)
        elif float(n) == 0:
            x0 = np.array([0.0, float(initial_state)])
        else:
            x0 = np.array([float(initial_state) / float(n), 0.0])
        self._setup_shapes(A, B, C, D, scalar_output=True)
        self._has_feedthrough = True
        self.declare_input_port()
        if self._external_ic:
            self.declare_input_port("initial_state")
            # Captured once at the start time; u carries ki * (captured value) from then on.
            self.declare_discrete_state(default_value=0.0)
            self.declare_periodic_update(self._capture_initial_state, period=np.inf, offset=0.0)
        self.declare_continuous_state(default_value=jnp.asarray(x0), ode=self._ode)
        self.declare_output_port(self._output, requires_inputs=[0])

    def _matrices(self, params):
        return pid_state_space(params["kp"], params["ki"], params["kd"], params["n"])

    def _ode(self, time, state, e, *rest, **params):
        A, B, _, _ = self._matrices(params)
        return A @ state.continuous_state + B @ self._input_vector(e)

    def _output(self, time, state, e, *rest, **params):
        _, _, C, D = self._matrices(params)
        y = C @ state.continuous_state + D @ self._input_vector(e)
        if self._external_ic:
            y = y + params["ki"] * state.discrete_state
        return y[0]

    def _capture_initial_state(self, time, state, e, ic, **params):
        return jnp.reshape(jnp.asarray(ic, dtype=jnp.float64), ())


PIDContinuous = PID


@block_info(
    category="control",
    summary="Filtered derivative y = N s/(s + N) u.",
    description=(
        "Approximates du/dt with a first-order filter of bandwidth N (filter_coefficient): x' = -N x + u, "
        "y = N (u - N x). The state starts at zero, so a non-zero u(0) gives an initial transient of width "
        "about 1/N. Works element-wise on a scalar input."
    ),
    parameters={"filter_coefficient": ParamDoc("Filter bandwidth N; larger is closer to an ideal derivative.",
                                               unit="rad/s")},
    inputs=[PortDoc("in_0", "Signal u (scalar).", shape="()")],
    outputs=[PortDoc("out_0", "Filtered derivative of u.", shape="()")],
    example="Derivative(filter_coefficient=100.0)",
)
class Derivative(LTISystemBase):
    def __init__(self, filter_coefficient=100.0, **kwargs):
        super().__init__(**kwargs)
        if not float(filter_coefficient) > 0:
            raise ParameterError(f"{_label(self)}: filter_coefficient={filter_coefficient!r} must be positive")
        self.declare_dynamic_parameter("filter_coefficient", float(filter_coefficient))
        N = float(filter_coefficient)
        A, B, C, D = self._matrices({"filter_coefficient": N})
        self._declare_lti(np.asarray(A), np.asarray(B), np.asarray(C), np.asarray(D), None, scalar_output=True)

    def _matrices(self, params):
        N = params["filter_coefficient"]
        xp = jnp if not isinstance(N, (int, float)) else np
        return (xp.reshape(-N, (1, 1)), xp.ones((1, 1)), xp.reshape(-N * N, (1, 1)), xp.reshape(N, (1, 1)))


class _DiscreteLTIBase(LeafSystem, _LTIShapes, abc.ABC):
    """x[k+1] = A x[k] + B u[k] each dt; y[k] = C x[k] + D u[k] held over [t_k, t_k + dt)."""

    def _declare_discrete_lti(self, dt, A, B, C, D, initialize_states, scalar_output: bool) -> None:
        dt = float(dt)
        if not dt > 0:
            raise ParameterError(f"{_label(self)}: dt={dt!r} must be a positive sample period in seconds")
        self.dt = dt
        self._setup_shapes(A, B, C, D, scalar_output)
        x0 = self._initial_state(initialize_states)
        self.declare_input_port()
        self.declare_discrete_state(default_value=jnp.asarray(x0, dtype=jnp.float64))
        # The output is sampled at each tick and held (as dlsim's y[k] = C x[k] + D u[k]); it reads
        # the input at the tick only when D has a non-zero entry, so loops through the plant close.
        y0 = self._shape_output(jnp.asarray(C @ x0))
        self.declare_output_port(self._output, period=dt, offset=0.0, default_value=y0,
                                 requires_inputs=self._has_feedthrough)
        self.declare_periodic_update(self._update, period=dt, offset=0.0)

    @abc.abstractmethod
    def _matrices(self, params: dict) -> tuple:
        """(A, B, C, D) for these parameter values."""

    def _update(self, time, state, u, **params):
        A, B, _, _ = self._matrices(params)
        return A @ state.discrete_state + B @ self._input_vector(u)

    def _output(self, time, state, u, **params):
        _, _, C, D = self._matrices(params)
        y = C @ state.discrete_state
        if self._has_feedthrough:
            y = y + D @ self._input_vector(u)
        return self._shape_output(y)


@block_info(
    category="control",
    summary="Discrete state-space system x[k+1] = Ax[k] + Bu[k], y[k] = Cx[k] + Du[k].",
    description=(
        "Updates every dt seconds starting at the start time. The output y[k] is computed at tick k from the "
        "state before the update and the input sampled then, and held until the next tick, so the recorded "
        "output matches scipy.signal.dlsim sample for sample. Being sampled, the output never feeds through "
        "continuously, so the block breaks algebraic loops. A, B, C, D are dynamic parameters."
    ),
    parameters={**_MATRIX_DOCS,
                "dt": ParamDoc("Sample period.", unit="s"),
                "initialize_states": ParamDoc("Initial state x[0], length n; zeros by default.", type="array")},
    inputs=[PortDoc("in_0", "Input u, sampled at each tick.", shape="(m,), or scalar when m = 1")],
    outputs=[PortDoc("out_0", "Output y[k], held between ticks.", shape="(p,), or scalar when C is a row")],
    example="LTISystemDiscrete(A=[[0.9]], B=[[0.1]], C=[[1.0]], D=[[0.0]], dt=0.1)",
    example_args={"A": [[0.9]], "B": [[0.1]], "C": [[1.0]], "D": [[0.0]], "dt": 0.1},
)
class LTISystemDiscrete(_StateSpaceMembers, _DiscreteLTIBase):
    def __init__(self, A, B, C, D, dt, initialize_states=None, **kwargs):
        super().__init__(**kwargs)
        scalar_output = np.ndim(C) < 2
        A, B, C, D = state_space_matrices(_label(self), A, B, C, D)
        for name, value in zip("ABCD", (A, B, C, D)):
            self.declare_dynamic_parameter(name, value)
        self.declare_static_parameter("dt", float(dt))
        self._declare_discrete_lti(dt, A, B, C, D, initialize_states, scalar_output)

    def _matrices(self, params):
        return params["A"], params["B"], params["C"], params["D"]


@block_info(
    category="control",
    summary="Discrete SISO transfer function num(z)/den(z), sampled every dt.",
    description=(
        "Coefficients are in descending powers of z (as scipy.signal.dlti and python-control's tf(num, den, dt)): "
        "num=[0.1], den=[1, -0.9] is 0.1/(z - 0.9). Realised in controllable canonical form and updated every dt; "
        "the output y[k] is held over [t_k, t_k + dt) and matches scipy.signal.dlsim."
    ),
    parameters={
        "dt": ParamDoc("Sample period.", unit="s"),
        "num": ParamDoc("Numerator coefficients, highest power of z first.", type="array"),
        "den": ParamDoc("Denominator coefficients, highest power of z first; degree >= that of num.", type="array"),
        "initialize_states": ParamDoc("Initial state of the canonical realisation; zeros by default.", type="array"),
    },
    inputs=[PortDoc("in_0", "Input u, sampled at each tick.", shape="()")],
    outputs=[PortDoc("out_0", "Output y[k], held between ticks.", shape="()")],
    example="TransferFunctionDiscrete(dt=0.1, num=[0.1], den=[1.0, -0.9])",
    example_args={"dt": 0.1, "num": [0.1], "den": [1.0, -0.9]},
)
class TransferFunctionDiscrete(_DiscreteLTIBase):
    def __init__(self, dt, num, den, initialize_states=None, **kwargs):
        super().__init__(**kwargs)
        self.declare_static_parameter("dt", float(dt))
        self.declare_static_parameter("num", np.asarray(num, dtype=float))
        self.declare_static_parameter("den", np.asarray(den, dtype=float))
        A, B, C, D = transfer_function_to_state_space(_label(self), num, den)
        self.A, self.B, self.C, self.D = A, B, C, D
        self._declare_discrete_lti(dt, A, B, C, D, initialize_states, scalar_output=True)

    def _matrices(self, params):
        return tuple(jnp.asarray(M) for M in (self.A, self.B, self.C, self.D))
