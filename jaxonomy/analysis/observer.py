"""`with_observer`: a plant and a state estimator wired into one diagram.

```python
from jaxonomy.analysis import with_observer

plant_and_kf = with_observer(plant, KalmanFilter(dt, A, B, C, D, Q, R, x0, P0))
# inputs:  "u"      (drives the plant and the observer alike)
# outputs: "y"      (the plant's measurement), "x_hat" (the estimate)
```
"""

from __future__ import annotations

from ..framework.diagram import Diagram, DiagramBuilder
from ..framework.errors import BuilderError
from ..framework.system_base import SystemBase

__all__ = ["with_observer"]


def _port(ports, index: int, what: str, system: SystemBase):
    if not 0 <= index < len(ports):
        raise BuilderError(
            f"with_observer: {what}={index} is out of range; '{system.name}' has {len(ports)} such port(s)"
        )
    return ports[index]


def with_observer(plant: SystemBase, observer: SystemBase, *, plant_u_port: int = 0, plant_y_port: int = 0,
                  name: str | None = None) -> Diagram:
    """A diagram of `plant` and `observer` where the observer sees what the plant sees.

    The observer's inputs are (0) u and (1) y, as every estimator in
    `jaxonomy.library` declares them. The plant's input `plant_u_port` and the
    observer's u share the exported input "u"; the plant's output `plant_y_port`
    feeds the observer's y and is exported as "y"; the observer's output 0 is
    exported as "x_hat". Connect a controller or a source to "u" from outside.

    Raises `BuilderError` if a port index is out of range or the observer does
    not have the (u, y) inputs.
    """
    if len(observer.input_ports) < 2:
        raise BuilderError(
            f"with_observer: observer '{observer.name}' needs inputs (u, y), it has {len(observer.input_ports)}; "
            "pass a state estimator such as KalmanFilter or Luenberger"
        )
    u_in = _port(plant.input_ports, plant_u_port, "plant_u_port", plant)
    y_out = _port(plant.output_ports, plant_y_port, "plant_y_port", plant)
    builder = DiagramBuilder()
    builder.add(plant, observer)
    builder.connect(y_out, observer.input_ports[1])
    builder.export_input([u_in, observer.input_ports[0]], name="u")
    builder.export_output(y_out, name="y")
    builder.export_output(observer.output_ports[0], name="x_hat")
    return builder.build(name=name or f"{plant.name}_with_{observer.name}")
