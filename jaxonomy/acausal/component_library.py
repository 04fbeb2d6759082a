"""Every acausal component in one namespace, with domain-prefixed aliases for the names
that two domains share (`RotationalSpring`, `TranslationalDamper`, `TranslationalSpeedSource`, ...); the fluid
domain's are all prefixed (`FluidProperties`, `FluidClosedVolume`, `FluidMassflowSource`, ...)."""

from __future__ import annotations

from . import battery, electrical, fluid, hydraulic, rotational, thermal, translational

__all__: list[str] = []
for _mod in (electrical, thermal, hydraulic, battery):
    for _n in _mod.__all__:
        globals()[_n] = getattr(_mod, _n)
        __all__.append(_n)
for _prefix, _mod in (("Rotational", rotational), ("Translational", translational)):
    for _n in _mod.__all__:
        globals()[f"{_prefix}{_n}"] = getattr(_mod, _n)
        __all__.append(f"{_prefix}{_n}")
for _n in ("Inertia", "TorqueSource", "FixedAngle", "TorqueSensor", "GearRatio", "Gear", "Clutch", "IdealPlanetary",
           "Engine", "IdealWheel", "LeadScrew"):
    globals()[_n] = getattr(rotational, _n)
    __all__.append(_n)
for _n in ("Mass", "ForceSource", "FixedPosition", "ForceSensor", "HardStop"):
    globals()[_n] = getattr(translational, _n)
    __all__.append(_n)
for _n in fluid.__all__:  # the fluid domain shares names with hydraulic: FluidMassflowSource, ...
    _alias = _n if _n.startswith("Fluid") else f"Fluid{_n}"
    globals()[_alias] = getattr(fluid, _n)
    __all__.append(_alias)
del _mod, _n, _prefix, _alias
