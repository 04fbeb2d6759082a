"""Input and output ports, and the dependency tickets used for feedthrough."""

from __future__ import annotations

import contextlib
import enum
import itertools
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # pragma: no cover
    from .system_base import SystemBase

__all__ = ["DependencyTicket", "PortTicket", "PortBase", "InputPort", "OutputPort", "PortList"]


class DependencyTicket(enum.IntEnum):
    nothing = 0
    time = 1
    xc = 2
    xd = 3
    mode = 4
    x = 5
    p = 6
    all_sources_except_input_ports = 7
    u = 8
    all_sources = 9
    xcdot = 10


class PortTicket(int):
    """A port's dependency ticket (`port.ticket`): an int above every `DependencyTicket`,
    unique to the port. In `prerequisites_of_calc=[block.input_ports[0].ticket]` it
    declares that a callback reads that input (and no other)."""

    port: "PortBase"

    def __new__(cls, value: int, port: "PortBase") -> "PortTicket":
        ticket = super().__new__(cls, value)
        ticket.port = port
        return ticket


_TICKETS = itertools.count(1000)  # ids only; nothing depends on their values


class PortBase:
    direction = ""

    def __init__(self, system: "SystemBase", index: int, name: str, units: Any = None):
        self.system = system
        self.index = index
        self.name = name
        self.units = units
        self.ticket = PortTicket(next(_TICKETS), self)

    @property
    def locator(self) -> tuple:
        return (self.system, self.index)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.system.name}.{self.name})"


class InputPort(PortBase):
    direction = "in"

    def __init__(self, system, index, name, units=None):
        super().__init__(system, index, name, units)
        self.fixed_value: Any = None

    def eval(self, context: Any) -> Any:
        """The value this input sees at `context` (the root context of a diagram
        that contains the block, or the block's own context if it is the root)."""
        from .plan import eval_input_port

        return eval_input_port(self, context)

    def fix_value(self, value: Any) -> None:
        """Pin this input to a constant (for a block simulated on its own)."""
        import jax.numpy as jnp

        self.fixed_value = jnp.asarray(value)
        self.system._structure_changed()

    def unfix(self) -> None:
        self.fixed_value = None
        self.system._structure_changed()

    @contextlib.contextmanager
    def fixed(self, value: Any):
        self.fix_value(value)
        try:
            yield self
        finally:
            self.unfix()


class OutputPort(PortBase):
    """An output port; `eval(context)` computes its value at that context."""

    direction = "out"

    def __init__(
        self,
        system,
        index,
        name,
        callback: Callable | None = None,
        feedthrough: tuple[int, ...] = (),
        cache_index: int | None = None,
        units=None,
    ):
        super().__init__(system, index, name, units)
        self.callback = callback
        self.feedthrough = feedthrough  # indices of the inputs this output reads directly
        self.cache_index = cache_index  # set for sample-and-hold outputs

    def eval(self, context: Any) -> Any:
        from .plan import eval_port

        return eval_port(self, context)


class PortList(list):
    """A list of ports whose out-of-range errors name the block and its ports."""

    def __init__(self, system: "SystemBase", kind: str):
        super().__init__()
        self._system = system
        self._kind = kind

    def __getitem__(self, index):
        try:
            return super().__getitem__(index)
        except IndexError:
            names = [p.name for p in self] or ["none"]
            raise IndexError(
                f"{type(self._system).__name__} '{self._system.name}' has {len(self)} {self._kind} port(s) "
                f"({', '.join(names)}); index {index} is out of range"
            ) from None
