"""`@ports`: ports declared on the class, outputs configured afterwards."""

from __future__ import annotations

import re
import types

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework import ports_decorator
from jaxonomy.framework.errors import BuildError
from jaxonomy.framework.ports_decorator import ports


def _jx_namespace():
    return types.SimpleNamespace(**{n: getattr(jx, n) for n in ("LeafSystem", "DiagramBuilder", "simulate")},
                                 ports=ports)


def test_docstring_example_runs():
    (code,) = re.findall(r"```python\n(.*?)```", ports_decorator.__doc__, flags=re.S)
    namespace = {"jx": _jx_namespace()}
    exec(code.replace("import jaxonomy as jx\n", ""), namespace)
    s = namespace["s"]
    assert [p.name for p in s.input_ports] == ["in_0", "in_1"]
    assert [p.name for p in s.output_ports] == ["out_0"]


@ports(inputs=["a", "b"], outputs=["sum", "diff"])
class SumDiff(jx.LeafSystem):
    def __init__(self, scale=1.0, **kwargs):
        super().__init__(**kwargs)
        self.declare_dynamic_parameter("scale", scale)
        self.ports_seen_in_body = len(self.input_ports) + len(self.output_ports)


class ScaledSumDiff(SumDiff):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.configure_output_port(0, lambda t, s, a, b, scale: scale * (a + b))
        self.configure_output_port(1, lambda t, s, a, b, scale: scale * (a - b))


class Const(jx.LeafSystem):
    def __init__(self, value, **kwargs):
        super().__init__(**kwargs)
        self.declare_output_port(lambda t, s: jnp.asarray(value), requires_inputs=False)


def test_named_ports_are_declared_after_the_body():
    blk = SumDiff(name="sd")
    assert blk.ports_seen_in_body == 0
    assert [p.name for p in blk.input_ports] == ["a", "b"]
    assert [p.name for p in blk.output_ports] == ["sum", "diff"]
    assert all(p.callback is None for p in blk.output_ports)
    assert blk.get_parameter("scale") == 1.0


def test_subclass_configures_outputs_and_simulates():
    builder = jx.DiagramBuilder()
    a, b, sd = builder.add(Const(5.0, name="a"), Const(2.0, name="b"), ScaledSumDiff(scale=3.0, name="sd"))
    builder.connect(a.output_ports[0], sd.input_ports[0])
    builder.connect(b.output_ports[0], sd.input_ports[1])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0),
                      recorded_signals={"sum": sd.output_ports[0], "diff": sd.output_ports[1]})
    np.testing.assert_allclose(res.outputs["sum"], 21.0)
    np.testing.assert_allclose(res.outputs["diff"], 9.0)


def test_counts_number_after_ports_the_body_declared():
    @ports(inputs=2, outputs=1)
    class Mixed(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_input_port(name="trigger")

    blk = Mixed()
    assert [p.name for p in blk.input_ports] == ["trigger", "in_1", "in_2"]
    assert [p.name for p in blk.output_ports] == ["out_0"]


def test_decorated_subclass_of_decorated_class_adds_its_own_ports():
    @ports(inputs=["extra"])
    class More(SumDiff):
        pass

    blk = More()
    assert [p.name for p in blk.input_ports] == ["a", "b", "extra"]


def test_unconfigured_output_raises_naming_block_and_port():
    builder = jx.DiagramBuilder()
    a, b, sd = builder.add(Const(1.0, name="a"), Const(2.0, name="b"), SumDiff(name="sd"))
    builder.connect(a.output_ports[0], sd.input_ports[0])
    builder.connect(b.output_ports[0], sd.input_ports[1])
    diagram = builder.build()
    with pytest.raises(BuildError, match=re.escape("SumDiff 'sd': output 1 ('diff') has no callback; give it one "
                                                   "with configure_output_port(1, callback)")):
        jx.simulate(diagram, diagram.create_context(), (0.0, 1.0), recorded_signals={"d": sd.output_ports[1]})


def test_bad_arguments_are_reported():
    with pytest.raises(TypeError, match="@ports decorates LeafSystem subclasses"):
        ports(inputs=1)(object)
    with pytest.raises(BuildError, match=r"@ports on Bad: inputs=-1 must be a count >= 0"):
        ports(inputs=-1)(type("Bad", (jx.LeafSystem,), {}))
    with pytest.raises(BuildError, match=r"@ports on Bad: outputs must be a list of names or a count, got 'y'"):
        ports(outputs="y")(type("Bad", (jx.LeafSystem,), {}))
    with pytest.raises(BuildError, match=r"@ports on Bad: input names must be non-empty strings, got 3"):
        ports(inputs=["u", 3])(type("Bad", (jx.LeafSystem,), {}))
    with pytest.raises(BuildError, match=r"port names \['x'\] are used more than once"):
        ports(inputs=["x"], outputs=["x"])(type("Bad", (jx.LeafSystem,), {}))


def test_name_clash_with_the_body_is_reported_at_construction():
    @ports(inputs=["u"])
    class Clash(jx.LeafSystem):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare_input_port(name="u")

    with pytest.raises(BuildError, match="Clash 'c': port name 'u' is already used"):
        Clash(name="c")
