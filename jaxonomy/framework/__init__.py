"""Systems, contexts, ports, parameters and events: the base layer."""

from __future__ import annotations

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
