"""`AcausalCompiler`: from components and connections to a semi-explicit DAE.

Stages (each timed in `compiler.stage_times`):

1. `diagram_processing()`: connection sets give potential equalities and flow
   balances; the model checks (unconnected ports, circuits without ground,
   voltage sources in parallel); alias elimination (`a = ±b`, `a = 0`).
2. `index_reduction()`: equation/unknown count, Pantelides' algorithm
   (differentiating the equations of structurally singular subsets), dummy
   derivatives (Mattsson-Söderlind, pivoting on the Jacobian at the initial guess),
   then a matching and BLT ordering of the index-1 system. Blocks of one equation
   linear in its unknown, and small linear blocks, are solved symbolically; the
   rest stay implicit (rows of zeros in the mass matrix).
3. `generate_acausal_system()`: consistent initialisation, with `scale=True` the state
   and equation scaling (`scaling.py`), and the `AcausalSystem`.

This module holds the compiler's driver and stage 3; stages 1 and 2 are
mixins beside it: `diagram_processing.py` (connection sets, model checks,
equations), `alias_elimination.py` (alias and constant elimination) and
`index_reduction.py` (Pantelides, dummy derivatives, BLT). Code generation is
`codegen.py`, the graph algorithms `structure.py`.
"""

from __future__ import annotations

import sys
import time as _time

import numpy as np

from .alias_elimination import AliasElimination
from .core import EqnEnv
from .diagram import AcausalDiagram
from .diagram_processing import DiagramProcessing
from .errors import AcausalCompilerError
from .index_reduction import IndexReduction

__all__ = ["AcausalCompiler", "SemiExplicitDAE"]


class SemiExplicitDAE:
    """The generated system: `x` lists the state symbols (differential first, then
    algebraic), `n_ode` how many are differential, `mass_matrix` its diagonal."""

    def __init__(self, x, n_ode, source, names) -> None:
        self.x = list(x)
        self.n_ode = int(n_ode)
        self.source = source
        self.names = names

    @property
    def mass_matrix(self) -> np.ndarray:
        return np.array([1.0] * self.n_ode + [0.0] * (len(self.x) - self.n_ode))


class AcausalCompiler(DiagramProcessing, AliasElimination, IndexReduction):
    """Compile an `AcausalDiagram` into an `AcausalSystem`:

    ```python
    compiler = AcausalCompiler(ev, ad)
    block = compiler(name="rc")
    ```

    `scale=True` makes the block integrate each state divided by a nominal magnitude (a
    power of two estimated at the initial state) and equilibrates the algebraic rows, for
    models whose states differ by orders of magnitude (volts and micro-amps); sensors stay
    physical, `block.state_scale` gives the factors, `compiler.scaling` the details.
    `condition_number_threshold` is the condition number above which the compiler warns:
    a dummy-derivative pivot, and (with `scale=True`) the algebraic rows' Jacobian after
    scaling. `verbose=True` prints each stage's time and findings to stderr.
    """

    def __init__(self, eqn_env: EqnEnv, diagram: AcausalDiagram, scale: bool = False, verbose: bool = False,
                 condition_number_threshold: float = 1e4) -> None:
        if not isinstance(eqn_env, EqnEnv):
            raise TypeError("AcausalCompiler: the first argument must be the EqnEnv the components were built with")
        if not isinstance(diagram, AcausalDiagram):
            raise TypeError("AcausalCompiler: the second argument must be an AcausalDiagram")
        self.scale = bool(scale)
        self.scaling: dict | None = None  # with scale=True: the factors and condition numbers (scaling.py)
        self.ev = eqn_env
        self.diagram = diagram
        self.verbose = bool(verbose)
        self.condition_number_threshold = float(condition_number_threshold)
        self.stage_times: dict[str, float] = {}
        self._processed = False
        self._reduced = False
        self.sed: SemiExplicitDAE | None = None

    # ------------------------------------------------------------------ helpers
    def __call__(self, name: str = "acausal_system", leaf_backend: str = "jax", return_sed: bool = False):
        if leaf_backend != "jax":
            raise AcausalCompilerError(f"AcausalCompiler: leaf_backend={leaf_backend!r} is not supported; use 'jax'")
        self.diagram_processing()
        self.index_reduction()
        system = self.generate_acausal_system(name=name)
        return (system, self.sed) if return_sed else system

    def _timed(self, stage: str, start: float) -> None:
        self.stage_times[stage] = self.stage_times.get(stage, 0.0) + _time.perf_counter() - start
        if self.verbose:
            print(f"[acausal {self.diagram.name}] {stage}: {self.stage_times[stage] * 1e3:.1f} ms"
                  + self._stage_summary(stage), file=sys.stderr)

    def _stage_summary(self, stage: str) -> str:
        if stage == "diagram_processing":
            return (f" ({len(self.diagram.comps)} components, {len(self.connection_sets)} connection sets, "
                    f"{len(self.eqs)} equations after alias elimination)")
        if stage == "pantelides":
            return f" ({self.n_differentiated} equations differentiated)"
        if stage == "dummy_derivatives":
            return f" (dummy derivatives: {sorted(d.name for d in self.dummy_derivatives) or 'none'})"
        if stage == "scaling" and self.scaling is not None:
            d = self.scaling["state_scale"]
            return (f" (state scales {d.min():.3g}..{d.max():.3g}; algebraic Jacobian condition "
                    f"{self.scaling['condition_before']:.3g} -> {self.scaling['condition_after']:.3g})")
        if stage == "blt":
            return (f" ({len(self.blocks)} blocks, {len(self.explicit)} solved explicitly, "
                    f"{len(self.implicit_vars)} algebraic rows, {len(self.states)} states)")
        return ""

    def _origin_of(self, sym) -> str:
        var = self.var_info.get(sym)
        if var is not None:
            return f"{type(var.component).__name__} '{var.component.name}' ({var.local})"
        base = self.ev.base(sym)
        if base is not None:
            return f"the derivative of {self._origin_of(base)}"
        return sym.name

    # ---------------------------------------------------------- stage 3
    def generate_acausal_system(self, name: str = "acausal_system"):
        from .system import AcausalSystem

        model, z0 = self.generate_model()
        start = _time.perf_counter()
        system = AcausalSystem(model, z0, name=name)
        self._timed("leaf_system", start)
        return system

    def generate_model(self):
        """Stage 3 up to the block: `(model, z0)`, the generated model (wrapped for scaling with
        `scale=True`) and the consistent initial state it integrates from, which
        `AcausalSystem(model, z0, name=...)` turns into a block."""
        from .codegen import build_model
        from .initial_state import InitialStateSolver

        self.index_reduction()
        start = _time.perf_counter()
        model = build_model(self)
        self.sed = model.sed
        self._timed("codegen", start)
        start = _time.perf_counter()
        z0 = model.consistent_initial_state()
        # The same solve in JAX, for other parameter values (initial_state.py); a scaled model keeps it.
        model.initial_solver = InitialStateSolver(model, z0)
        self._timed("initialization", start)
        if self.scale and len(z0):
            model, z0 = self._scaled(model, z0)
        return model, z0

    def _scaled(self, model, z0):
        """`scale=True`: wrap `model` so that it integrates `z / d` (see `scaling.py`); returns
        the wrapped model and its initial state. Warns when the algebraic rows' Jacobian is
        still worse conditioned than `condition_number_threshold` after scaling."""
        import warnings

        from .scaling import ScaledModel, scale_factors

        start = _time.perf_counter()
        info = scale_factors(model, z0)
        self.scaling = info
        scaled = ScaledModel(model, info["state_scale"], info["residual_scale"])
        self._timed("scaling", start)
        if info["condition_after"] > self.condition_number_threshold:
            warnings.warn(
                f"AcausalCompiler '{self.diagram.name}': after scaling, the Jacobian of the algebraic equations "
                f"with respect to the algebraic states has condition number {info['condition_after']:.3g} at the "
                f"initial state (above condition_number_threshold={self.condition_number_threshold:g}); the "
                "implicit solver may converge slowly: check parameters of very different magnitudes "
                "(e.g. a switch's Ron and Roff)", UserWarning, stacklevel=4)
        return scaled, np.asarray(z0, dtype=float) / info["state_scale"]
