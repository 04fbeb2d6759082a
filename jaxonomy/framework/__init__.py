"""Systems, contexts, ports, parameters and events: the base layer."""

from __future__ import annotations

import importlib

from .context import DiagramContext, LeafContext
from .diagram import Diagram, DiagramBuilder
from .errors import *  # noqa: F401,F403
from .errors import __all__ as _errors_all
from .functions import submodel_function
from .leaf_system import LeafSystem, PeriodicUpdate, ZeroCrossingEvent
from .parameters import Parameter, parameters
from .plan import EvaluationPlan, get_plan
from .ports import DependencyTicket, InputPort, OutputPort
from .state import LeafState

__all__ = [
    "Diagram",
    "DiagramBuilder",
    "DiagramContext",
    "DependencyTicket",
    "EvaluationPlan",
    "InputPort",
    "LeafContext",
    "LeafState",
    "LeafSystem",
    "OutputPort",
    "Parameter",
    "PeriodicUpdate",
    "ZeroCrossingEvent",
    "get_plan",
    "parameters",
    "submodel_function",
    *_errors_all,
]

# The containers live in `jaxonomy.library.containers` (they are blocks); Jaxonomy 3.1
# code imports them from here. They resolve on first access, so nothing in the
# framework imports the library.
_CONTAINERS = ("EnabledMode", "EnabledStateMode", "TriggerEdge", "WhenDisabled", "EnabledSubsystem", "Conditional",
               "TriggeredSubsystem", "ZeroCrossingTriggeredSubsystem", "ForEach", "ReplicatedFunction", "ForLoop",
               "WhileLoop")


def __getattr__(name: str):
    if name in _CONTAINERS:
        return getattr(importlib.import_module("jaxonomy.library.containers"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
