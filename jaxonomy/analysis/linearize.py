"""`linearize`: exact Jacobians of a system at an operating point.

```python
import jaxonomy as jx

lin = jx.linearize(diagram, context, input_port=plant.input_ports[0], output_port=plant.output_ports[0])
lin.A, lin.B, lin.C, lin.D     # x' = A dx + B du, dy = C dx + D du
lin.eigenvalues(), lin.is_stable()
plant_lti = lin.to_lti(name="plant_lin")
```
The Jacobians come from `jax.jacfwd` through the evaluation plan, so they are
exact (no finite-difference step to choose). The input port may be any
block's input inside the diagram: the loop is opened there, so that input
reads `u` instead of its connected source (whose value at the operating
point is `u`'s operating value). Lists of ports are stacked, in order:
`linearize(model, inputs=["plant.0"], outputs=["plant.0", "sensor.1"])`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import numpy as np

from .open_loop import OpenLoopModel, PortSpec, evaluate_linearization, open_loop

__all__ = ["LinearizedSystem", "OperatingPoint", "linearize", "linearize_to_lti", "linearize_model"]


@dataclasses.dataclass(frozen=True)
class OperatingPoint:
    """Where a system was linearised: time, flat state `x`, stacked inputs `u`
    and outputs `y`, the context holding that state (None if unknown), and
    `input_values`, `u` split per input port (pass the whole operating point as
    `linearize(..., u0=op)` to linearise there).
    `residual` is x' (continuous) or x[k+1] - x[k] (discrete) there; it is zero
    at an equilibrium."""

    time: float
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    residual: np.ndarray | None = None
    input_values: tuple = ()
    context: Any = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def is_equilibrium(self) -> bool:
        return self.residual is not None and bool(np.all(np.abs(self.residual) < 1e-8))


@dataclasses.dataclass(frozen=True)
class LinearizedSystem:
    """A linear state-space model `x' = A x + B u, y = C x + D u` (in deviations
    from `operating_point`), discrete-time when `dt` is set: x[k+1] = A x[k] + B u[k].

    `state_names`, `input_names`, `output_names` label the rows and columns.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    operating_point: OperatingPoint | None = None
    dt: float | None = None
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    name: str | None = None

    @property
    def sizes(self) -> tuple[int, int, int]:
        """(number of states, inputs, outputs)."""
        return self.A.shape[0], self.B.shape[1], self.C.shape[0]

    def is_discrete(self) -> bool:
        return self.dt is not None

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A (the poles)."""
        return np.linalg.eigvals(np.asarray(self.A, dtype=float)) if self.A.size else np.zeros(0, complex)

    def is_stable(self, tol: float = 0.0) -> bool:
        """All eigenvalues strictly inside the stability region (Re < -tol, or |z| < 1 - tol)."""
        eig = self.eigenvalues()
        if self.is_discrete():
            return bool(np.all(np.abs(eig) < 1.0 - tol))
        return bool(np.all(eig.real < -tol))

    def to_lti(self, name: str | None = None):
        """An `LTISystem` (or `LTISystemDiscrete` when dt is set) block with these matrices; state starts at 0."""
        # The one edge from analysis to the library, taken only when called: the API returns a
        # library block here, and analysis otherwise stays below the library (docs/architecture.md).
        from ..library.linear_system import LTISystem, LTISystemDiscrete

        name = name or self.name
        kwargs = {} if name is None else {"name": name}
        mats = [np.asarray(M, dtype=float) for M in (self.A, self.B, self.C, self.D)]
        if self.is_discrete():
            return LTISystemDiscrete(*mats, dt=self.dt, **kwargs)
        return LTISystem(*mats, **kwargs)

    def to_scipy_lti(self):
        """`scipy.signal.StateSpace` (with `dt` when discrete)."""
        import scipy.signal

        mats = [np.asarray(M, dtype=float) for M in (self.A, self.B, self.C, self.D)]
        if self.is_discrete():
            return scipy.signal.StateSpace(*mats, dt=self.dt)
        return scipy.signal.StateSpace(*mats)

    def to_control(self):
        """A python-control `StateSpace` (needs the `control` package)."""
        import control

        mats = [np.asarray(M, dtype=float) for M in (self.A, self.B, self.C, self.D)]
        return control.ss(*mats, self.dt if self.is_discrete() else 0)


def linearize_model(model: OpenLoopModel, x=None, u=None, name: str | None = None) -> LinearizedSystem:
    """Linearise an `OpenLoopModel` at (x, u), default its operating point."""
    x = np.asarray(model.x0 if x is None else x, dtype=float)
    u = np.asarray(model.u0 if u is None else u, dtype=float)
    fx, y, A, B, C, D = (np.asarray(v) for v in evaluate_linearization(model, x, u))
    residual = fx - np.asarray(x) if model.kind == "discrete" else fx
    ctx = model.context_with(x)
    values = tuple(np.asarray(v) for v in model.input_values(u))
    op = OperatingPoint(time=float(model.t), x=np.asarray(x), u=np.asarray(u), y=y, residual=residual,
                        input_values=values, context=ctx)
    return LinearizedSystem(A=A, B=B, C=C, D=D, operating_point=op, dt=model.dt, state_names=model.state_names,
                            input_names=model.input_names, output_names=model.output_names, name=name)


def linearize(
    system,
    base_context=None,
    name: str | None = None,
    output_index: int | Sequence[int] | None = None,
    input_port: PortSpec | None = None,
    output_port: PortSpec | None = None,
    *,
    inputs: Sequence[PortSpec] | None = None,
    outputs: Sequence[PortSpec] | None = None,
    u0: Any = None,
    context=None,
) -> LinearizedSystem:
    """Linearise `system` (a block or a diagram) at the operating point `base_context`.

    - `base_context` (alias `context`): states, time and parameters to linearise
      at; `system.create_context()` when omitted.
    - `input_port` / `inputs`: one port or a list of ports where the loop is opened
      and u enters; a port object, `"block.path.port"` (index or name), or an index
      of the root's own inputs. Default: the root system's input ports.
    - `output_port` / `outputs`: one or a list of output ports measured as y (same
      forms). Default: the root system's output ports.
    - `output_index`: keep only these rows of y (an index or a list).
    - `u0`: input values at the operating point, one per input (or a dict by port
      label); needed for inputs that are not connected to anything. A connected
      input defaults to its source's value at the operating point.
    - `name`: name of the block that `.to_lti()` builds.

    The state x is every continuous state, flattened in the simulator's layout;
    for a purely discrete system (one sample period) it is the discrete states
    plus the held outputs other blocks read, and the result has `dt` set.

    Returns a `LinearizedSystem`. Raises `BuildError` for unknown ports or mixed
    sample rates, `ParameterError` when an unconnected input's value is needed.

    ```python
    lin = linearize(pendulum, ctx)                      # a block on its own
    lin = linearize(diagram, ctx, inputs=["ctrl.0"], outputs=["plant.0"])   # loop opened at ctrl's input
    ```
    """
    if context is not None:
        if base_context is not None:
            raise TypeError("linearize: pass the context once, as base_context or context")
        base_context = context
    if inputs is not None and input_port is not None:
        raise TypeError("linearize: pass input_port or inputs, not both")
    if outputs is not None and output_port is not None:
        raise TypeError("linearize: pass output_port or outputs, not both")
    ins = inputs if inputs is not None else input_port
    outs = outputs if outputs is not None else output_port
    model = open_loop(system, base_context, ins, outs, u0=u0)
    lin = linearize_model(model, name=name)
    if output_index is not None:
        rows = np.atleast_1d(np.asarray(output_index, dtype=int))
        names = tuple(lin.output_names[r] for r in rows) if lin.output_names else ()
        op = lin.operating_point
        op = dataclasses.replace(op, y=op.y[rows])
        lin = dataclasses.replace(lin, C=lin.C[rows], D=lin.D[rows], output_names=names, operating_point=op)
    return lin


def linearize_to_lti(system, base_context=None, input_port: PortSpec | None = None,
                     output_port: PortSpec | None = None, name: str | None = None):
    """`linearize(...).to_lti(name)`: an LTI block of the linearisation."""
    return linearize(system, base_context, name=name, input_port=input_port, output_port=output_port).to_lti()
