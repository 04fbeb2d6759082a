"""Media of the `fluid` domain: density, internal energy and enthalpy as sympy expressions
of the pressure `P` (Pa) and temperature `T` (K), and the viscosity for pipe friction.

Two kinds, single phase only:

- `Liquid`: `rho = rho0 (1 + (P - P0)/beta - alpha (T - T0))` (linearised compressibility
  `beta` and thermal expansion `alpha`), `u = cp (T - T0)`.
- `IdealGas`: `rho = P / (R T)`, `u = (cp - R) T`.

Both have `h = u + P / rho`. The energy reference cancels out of every balance (a volume's
`d(m u)/dt = sum(M h) + Q` with `dm/dt = sum(M)`), so only differences of `u` and `h`
matter. `get("water")` returns a named medium; `MEDIA` lists them.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import sympy as sp

from .errors import AcausalModelError

__all__ = ["Medium", "Liquid", "IdealGas", "water", "hydraulic_oil", "air", "MEDIA", "get"]


class Medium(abc.ABC):
    """Base of the media: `density(P, T)`, `u(P, T)`, `h(P, T)` (sympy); subclasses have
    `name` and the viscosity `mu` (Pa s)."""

    @abc.abstractmethod
    def density(self, P: Any, T: Any) -> sp.Expr:
        """Density (kg/m^3) at pressure P (Pa) and temperature T (K)."""

    @abc.abstractmethod
    def u(self, P: Any, T: Any) -> sp.Expr:
        """Specific internal energy (J/kg) at P and T."""

    def h(self, P: Any, T: Any) -> sp.Expr:
        return self.u(P, T) + P / self.density(P, T)


@dataclasses.dataclass(frozen=True)
class Liquid(Medium):
    """A liquid: reference density `rho0` (kg/m^3) at `P0`, `T0`; bulk modulus `beta` (Pa);
    volumetric expansion `alpha` (1/K); heat capacity `cp` (J/(kg K)); viscosity `mu` (Pa s)."""

    name: str
    rho0: float
    beta: float
    alpha: float
    cp: float
    mu: float
    P0: float = 101325.0
    T0: float = 293.15

    def __post_init__(self) -> None:
        for field in ("rho0", "beta", "cp", "mu"):
            if not float(getattr(self, field)) > 0:
                raise AcausalModelError(f"Liquid '{self.name}': {field}={getattr(self, field)!r} must be positive")

    def density(self, P: Any, T: Any) -> sp.Expr:
        return sp.Float(self.rho0) * (1 + (P - self.P0) / sp.Float(self.beta) - sp.Float(self.alpha) * (T - self.T0))

    def u(self, P: Any, T: Any) -> sp.Expr:
        return sp.Float(self.cp) * (T - self.T0)


@dataclasses.dataclass(frozen=True)
class IdealGas(Medium):
    """An ideal gas: specific gas constant `R` (J/(kg K)), `cp` (J/(kg K)), viscosity `mu` (Pa s)."""

    name: str
    R: float
    cp: float
    mu: float

    def __post_init__(self) -> None:
        if not (float(self.R) > 0 and float(self.cp) > float(self.R) and float(self.mu) > 0):
            raise AcausalModelError(f"IdealGas '{self.name}': needs R > 0, cp > R and mu > 0")

    @property
    def cv(self) -> float:
        return float(self.cp) - float(self.R)

    def density(self, P: Any, T: Any) -> sp.Expr:
        return P / (sp.Float(self.R) * T)

    def u(self, P: Any, T: Any) -> sp.Expr:
        return sp.Float(self.cv) * T


water = Liquid("water", rho0=998.2, beta=2.2e9, alpha=2.07e-4, cp=4184.0, mu=1.0e-3)
hydraulic_oil = Liquid("hydraulic_oil", rho0=870.0, beta=1.5e9, alpha=7.0e-4, cp=1900.0, mu=0.04)
air = IdealGas("air", R=287.05, cp=1005.0, mu=1.81e-5)

MEDIA: dict[str, Medium] = {m.name: m for m in (water, hydraulic_oil, air)}


def get(fluid: Any) -> Medium:
    """The medium `fluid` (a `Medium`, or the name of one in `MEDIA`)."""
    if isinstance(fluid, Medium):
        return fluid
    if isinstance(fluid, str) and fluid in MEDIA:
        return MEDIA[fluid]
    raise AcausalModelError(f"unknown fluid {fluid!r}: use one of {sorted(MEDIA)} or a fluid_media.Liquid / "
                            "fluid_media.IdealGas")
