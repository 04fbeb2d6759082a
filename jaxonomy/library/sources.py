"""Sources: blocks with no inputs that produce a signal of time."""

from __future__ import annotations

from ..framework.metadata import ParamDoc, PortDoc, block_info
from .base import SourceBlock

__all__ = ["Constant"]


@block_info(
    category="sources",
    summary="Outputs a constant value.",
    description="y(t) = value for all t. The value may be a scalar or an array and is a dynamic parameter.",
    parameters={
        "value": "The value to output (scalar or array).",
        "dtype": ParamDoc("Optional dtype of the output; the value's own dtype when omitted.", type="str"),
        "units": ParamDoc("Optional unit annotation of the output.", type="str"),
    },
    outputs=[PortDoc("out_0", "The constant value.", shape="shape of value")],
    example="Constant(1.5)",
    example_args={"value": 1.0},
)
class Constant(SourceBlock):
    def __init__(self, value, dtype=None, units=None, **kwargs):
        super().__init__(lambda t, value: value, **kwargs)
        self.declare_dynamic_parameter("value", value, dtype=dtype)
        self.output_ports[0].units = units
