"""Every acausal component in one namespace, with domain-prefixed aliases for the names
that two domains share (`RotationalSpring`, `TranslationalDamper`, `TranslationalSpeedSource`, ...)."""

from __future__ import annotations

from . import battery, electrical, hydraulic, rotational, thermal, translational

__all__: list[str] = []
for _mod in (electrical, thermal, hydraulic, battery):
    for _n in _mod.__all__:
        globals()[_n] = getattr(_mod, _n)
        __all__.append(_n)
for _prefix, _mod in (("Rotational", rotational), ("Translational", translational)):
    for _n in _mod.__all__:
        globals()[f"{_prefix}{_n}"] = getattr(_mod, _n)
        __all__.append(f"{_prefix}{_n}")
for _n in ("Inertia", "TorqueSource", "FixedAngle", "TorqueSensor", "GearRatio", "IdealWheel", "LeadScrew"):
    globals()[_n] = getattr(rotational, _n)
    __all__.append(_n)
for _n in ("Mass", "ForceSource", "FixedPosition", "ForceSensor", "HardStop"):
    globals()[_n] = getattr(translational, _n)
    __all__.append(_n)
del _mod, _n, _prefix
