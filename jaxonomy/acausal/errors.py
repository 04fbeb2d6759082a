"""Errors of the acausal layer."""

from __future__ import annotations

from ..framework.errors import BuildError

__all__ = ["AcausalModelError", "AcausalCompilerError"]


class AcausalModelError(BuildError):
    """The model is wrong: an unconnected port, a circuit without ground, a bad parameter,
    conflicting initial conditions, more or fewer equations than unknowns."""


class AcausalCompilerError(BuildError):
    """The compiler cannot turn a valid-looking model into a DAE it can solve (for example an
    index reduction that needs the derivative of a causal input)."""


class AcausalInitializationWarning(UserWarning):
    """A weak (not fixed) initial value was changed to satisfy the model's equations."""


__all__.append("AcausalInitializationWarning")
