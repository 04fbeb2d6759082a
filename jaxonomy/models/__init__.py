"""Example systems (Pendulum, VanDerPol, ...) and the declarative model spec.

The example systems are in `examples.py`; the JSON-serialisable model spec used
by the MCP server and the command line is in `spec.py` and `build.py`.
"""

from __future__ import annotations

from .examples import *  # noqa: F401,F403
from .examples import __all__ as _examples_all

__all__ = list(_examples_all)
