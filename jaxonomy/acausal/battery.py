"""Battery cells and their series assemblies. Pins `"p"` (positive) and `"n"`; a current
into p charges the cell."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import sympy as sp

from .core import EqnEnv
from .diagram import AcausalDiagram
from .electrical import ElecTwoPin, check_table, piecewise_linear
from .errors import AcausalModelError

__all__ = ["BatteryCellECM", "BatteryCellTabular", "BatteryModule", "BatteryPack", "battery_module", "battery_pack"]


class BatteryCellECM(ElecTwoPin):
    """Equivalent-circuit cell: open-circuit voltage from (`ocv_soc`, `ocv_volts`), series
    resistance `R0` and one RC pair (`R1`, `C1`):
    `V = ocv(soc) + R0 I + v_rc`, `C1 v_rc' = I - v_rc / R1`, `soc' = I / (3600 capacity_Ah)`.
    With `enable_heat_port` the losses `R0 I^2 + v_rc^2 / R1` leave through the thermal port
    `"heat"`; outputs `"<name>_soc"`, `"<name>_v_rc"`, `"<name>_ocv"` as enabled."""

    def __init__(self, ev: EqnEnv, name: str | None = None, R0: float = 0.01, R1: float = 0.01, C1: float = 1000.0,
                 capacity_Ah: float = 1.0, ocv_soc: Any = (0.0, 1.0), ocv_volts: Any = (3.0, 4.2),
                 initial_soc: float = 0.5, initial_soc_fixed: bool = False, initial_v_rc: float = 0.0,
                 initial_v_rc_fixed: bool = False, enable_heat_port: bool = False, enable_soc_port: bool = False,
                 enable_v_rc_port: bool = False, enable_ocv_port: bool = False) -> None:
        super().__init__(ev, name)
        xs, ys = check_table(self, "ocv_soc", ocv_soc, "ocv_volts", ocv_volts)
        r0 = self.declare_parameter("R0", R0, nonnegative=True)
        r1 = self.declare_parameter("R1", R1, positive=True)
        c1 = self.declare_parameter("C1", C1, positive=True)
        cap = self.declare_parameter("capacity_Ah", capacity_Ah, positive=True)
        soc = self.declare_variable("soc", initial_soc, initial_soc_fixed)
        vrc = self.declare_variable("v_rc", initial_v_rc, initial_v_rc_fixed)
        ocv = piecewise_linear(soc, xs, ys)
        _rc_cell_equations(self, soc, vrc, cap, ocv, r0, r1, c1, enable_heat_port, enable_soc_port,
                           enable_v_rc_port, enable_ocv_port)


class BatteryCellTabular(ElecTwoPin):
    """Equivalent-circuit cell whose open-circuit voltage and RC elements are tables over the
    state of charge (linear interpolation, held constant outside `soc_pts`):
    `V = ocv(soc) + R0(soc) I + v_rc`, `C1(soc) v_rc' = I - v_rc / R1(soc)`,
    `soc' = I / (3600 capacity_Ah)`. Heat port and outputs as `BatteryCellECM`. The tables are
    fixed at build time; `capacity_Ah` is a dynamic parameter."""

    def __init__(self, ev: EqnEnv, name: str | None = None, capacity_Ah: float = 1.0, soc_pts: Any = (0.0, 1.0),
                 ocv_pts: Any = (3.0, 4.2), R0_pts: Any = (0.01, 0.01), R1_pts: Any = (0.01, 0.01),
                 C1_pts: Any = (1000.0, 1000.0), initial_soc: float = 0.5, initial_soc_fixed: bool = False,
                 initial_v_rc: float = 0.0, initial_v_rc_fixed: bool = False, enable_heat_port: bool = False,
                 enable_soc_port: bool = False, enable_v_rc_port: bool = False, enable_ocv_port: bool = False) -> None:
        super().__init__(ev, name)
        tables = {}
        for key, ys in (("ocv_pts", ocv_pts), ("R0_pts", R0_pts), ("R1_pts", R1_pts), ("C1_pts", C1_pts)):
            xs, tables[key] = check_table(self, "soc_pts", soc_pts, key, ys)
        for key, positive in (("R0_pts", False), ("R1_pts", True), ("C1_pts", True)):
            bad = tables[key] <= 0 if positive else tables[key] < 0
            if bad.any():
                raise AcausalModelError(f"BatteryCellTabular '{self.name}': every value of {key} must be "
                                        f"{'positive' if positive else 'non-negative'}; got {tables[key].tolist()}")
        cap = self.declare_parameter("capacity_Ah", capacity_Ah, positive=True)
        soc = self.declare_variable("soc", initial_soc, initial_soc_fixed)
        vrc = self.declare_variable("v_rc", initial_v_rc, initial_v_rc_fixed)
        ocv, r0, r1, c1 = (piecewise_linear(soc, xs, tables[k]) for k in ("ocv_pts", "R0_pts", "R1_pts", "C1_pts"))
        _rc_cell_equations(self, soc, vrc, cap, ocv, r0, r1, c1, enable_heat_port, enable_soc_port,
                           enable_v_rc_port, enable_ocv_port)


@dataclasses.dataclass
class BatteryModule:
    """Cells in series: connect to `(module.p_comp, "p")` and `(module.n_comp, "n")`."""

    name: str
    cells: list

    @property
    def p_comp(self):
        return self.cells[-1]

    @property
    def n_comp(self):
        return self.cells[0]


@dataclasses.dataclass
class BatteryPack:
    """Modules in series: connect to `(pack.p_comp, "p")` and `(pack.n_comp, "n")`."""

    name: str
    modules: list

    @property
    def p_comp(self):
        return self.modules[-1].p_comp

    @property
    def n_comp(self):
        return self.modules[0].n_comp

    @property
    def cells(self) -> list:
        return [c for m in self.modules for c in m.cells]


def _count(what: str, value: Any, name: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise AcausalModelError(f"{name}: {what}={value!r} must be a positive integer")
    return value


def battery_module(ev: EqnEnv, ad: AcausalDiagram, n_cells: int, cell_factory: Callable[..., Any] | None = None,
                   name: str = "module") -> BatteryModule:
    """Add `n_cells` cells in series to `ad`. `cell_factory(ev, name)` makes one cell
    (default: `BatteryCellECM` with its defaults); cells are named `f"{name}_cell{k}"`."""
    n_cells = _count("n_cells", n_cells, f"battery_module '{name}'")
    factory = cell_factory or (lambda ev_, name_: BatteryCellECM(ev_, name=name_))
    cells = [factory(ev, f"{name}_cell{k}") for k in range(n_cells)]
    for c in cells:
        ad.add_component(c)
    for a, b in zip(cells, cells[1:]):
        ad.connect(a, "p", b, "n")
    return BatteryModule(name, cells)


def battery_pack(ev: EqnEnv, ad: AcausalDiagram, n_modules: int, n_cells_per_module: int,
                 cell_factory: Callable[..., Any] | None = None, name: str = "pack") -> BatteryPack:
    """Add `n_modules` modules of `n_cells_per_module` cells, all in series."""
    n_modules = _count("n_modules", n_modules, f"battery_pack '{name}'")
    modules = [battery_module(ev, ad, n_cells_per_module, cell_factory, f"{name}_m{k}") for k in range(n_modules)]
    for a, b in zip(modules, modules[1:]):
        ad.connect(a.p_comp, "p", b.n_comp, "n")
    return BatteryPack(name, modules)


def _rc_cell_equations(cell, soc, vrc, cap, ocv, r0, r1, c1, enable_heat_port: bool, enable_soc_port: bool,
                       enable_v_rc_port: bool, enable_ocv_port: bool) -> None:
    """The one-RC-pair cell's equations (constant or SOC-dependent ocv, R0, R1, C1), its heat port and outputs."""
    cell.add_eqs(
        sp.Eq(cell.der(soc), cell.I / (3600 * cap)),
        sp.Eq(c1 * cell.der(vrc), cell.I - vrc / r1),
        sp.Eq(cell.V, ocv + r0 * cell.I + vrc),
    )
    if enable_heat_port:
        heat = cell.declare_port("heat", "thermal", "T", "Q")
        cell.add_eqs(sp.Eq(heat.flow, -(r0 * cell.I ** 2 + vrc ** 2 / r1)))
    if enable_soc_port:
        cell.declare_output("soc", soc)
    if enable_v_rc_port:
        cell.declare_output("v_rc", vrc)
    if enable_ocv_port:
        cell.declare_output("ocv", ocv)
