"""A Hypothesis state machine of random tool sequences against the in-memory server.

After every step: no call failed with anything but a ToolError (a crash reaches the client as
the SDK's bare "Error executing tool NAME"), a failed call left every model's export exactly as
it was, and `list_blocks` still answers. Used by tests/security/test_tool_sequences.py (bounded)
and bench/soak_tool_sequences.py (10,000 calls).
"""

from __future__ import annotations

import json
import re

import anyio.from_thread
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from mcp import Client

from mcp_server.limits import Limits
from mcp_server.server import build_server

BLOCK_TYPES = ["Constant", "Gain", "Integrator", "Adder", "PID", "Step", "Sine", "TransferFunction", "Saturation",
               "ExpressionODE", "DataSource", "ShiftRegister", "Relay", "NoSuchBlock", ""]
NAMES = ["a", "b", "c", "plant", "pid", "a.b", "", "x" * 80]
PORTS = ["a.out_0", "b.out_0", "c.in_0", "a.in_0", "b.in_0", "plant.0", "pid.0", "a.9", "nope", ".", "a."]
WEIRD = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                  st.text(max_size=12), st.lists(st.floats(-1e3, 1e3), max_size=4))
PARAMETERS = st.dictionaries(
    st.sampled_from(["value", "gain", "initial_state", "kp", "ki", "n_in", "operators", "num", "den", "states",
                     "equations", "file_name", "n_steps", "off_value", "upper_limit", "bogus"]),
    WEIRD, max_size=3)
BARE = re.compile(r"^Error executing tool \w+$")


class ToolSequences(RuleBasedStateMachine):
    simulate = False  # the soak turns simulations on; CI keeps to the quick tools

    def __init__(self) -> None:
        super().__init__()
        self._portal_cm = anyio.from_thread.start_blocking_portal()
        self.portal = self._portal_cm.__enter__()
        self._client_cm = self.portal.wrap_async_context_manager(Client(build_server(Limits(max_wall_time_s=60.0))))
        self.client = self._client_cm.__enter__()
        self.models: list[str] = []
        self.calls = 0

    def teardown(self) -> None:
        self._client_cm.__exit__(None, None, None)
        self._portal_cm.__exit__(None, None, None)

    # -- helpers ---------------------------------------------------------------
    def call(self, tool: str, arguments: dict):
        self.calls += 1
        result = self.portal.call(self.client.call_tool, tool, arguments)
        if result.is_error:
            text = result.content[0].text if result.content else ""
            assert not BARE.match(text.strip()), f"{tool}({arguments}) crashed: {text!r}"
        return result

    def exports(self) -> dict[str, str]:
        out = {}
        for mid in self.models:
            result = self.call("export_model", {"model_id": mid, "format": "json"})
            assert not result.is_error, result.content[0].text
            out[mid] = json.dumps(result.structured_content, sort_keys=True)
        return out

    def mutate(self, tool: str, arguments: dict) -> None:
        before = self.exports()
        result = self.call(tool, arguments)
        if result.is_error:
            assert self.exports() == before, f"failed {tool}({arguments}) changed a model"

    # -- rules -----------------------------------------------------------------
    @rule(name=st.text(max_size=20))
    def create_model(self, name):
        result = self.call("create_model", {"name": name})
        if not result.is_error:
            self.models.append(result.structured_content["model_id"])

    @precondition(lambda self: self.models)
    @rule(data=st.data(), block_type=st.sampled_from(BLOCK_TYPES), name=st.sampled_from(NAMES),
          parameters=PARAMETERS)
    def add_block(self, data, block_type, name, parameters):
        mid = data.draw(st.sampled_from(self.models))
        self.mutate("add_block", {"model_id": mid, "block_type": block_type, "name": name, "parameters": parameters})

    @precondition(lambda self: self.models)
    @rule(data=st.data(), source=st.sampled_from(PORTS), sink=st.sampled_from(PORTS))
    def connect(self, data, source, sink):  # ('target' is a reserved argument of @rule)
        self.mutate("connect", {"model_id": data.draw(st.sampled_from(self.models)), "source": source,
                                "target": sink})

    @precondition(lambda self: self.models)
    @rule(data=st.data(), block=st.sampled_from(NAMES), parameters=PARAMETERS)
    def set_parameters(self, data, block, parameters):
        self.mutate("set_parameters", {"model_id": data.draw(st.sampled_from(self.models)), "block": block,
                                       "parameters": parameters})

    @precondition(lambda self: self.models)
    @rule(data=st.data(), name=st.sampled_from(NAMES))
    def remove_block(self, data, name):
        self.mutate("remove_block", {"model_id": data.draw(st.sampled_from(self.models)), "name": name})

    @precondition(lambda self: self.models)
    @rule(data=st.data(), sink=st.sampled_from(PORTS))
    def disconnect(self, data, sink):
        self.mutate("disconnect", {"model_id": data.draw(st.sampled_from(self.models)), "target": sink})

    @precondition(lambda self: self.models)
    @rule(data=st.data())
    def validate(self, data):
        self.call("validate_model", {"model_id": data.draw(st.sampled_from(self.models))})

    @precondition(lambda self: self.models and self.simulate)
    @rule(data=st.data(), stop_time=st.one_of(st.floats(0.01, 5.0), st.floats(allow_nan=True), st.just(-1.0)))
    def simulate_model(self, data, stop_time):
        self.call("simulate", {"model_id": data.draw(st.sampled_from(self.models)), "stop_time": stop_time,
                               "plot": False})

    @precondition(lambda self: self.models)
    @rule(data=st.data())
    def delete_model(self, data):
        mid = data.draw(st.sampled_from(self.models))
        if not self.call("delete_model", {"model_id": mid}).is_error:
            self.models.remove(mid)

    @rule(mid=st.sampled_from(["m1", "m999", "", "../m1"]))
    def unknown_model(self, mid):
        if mid not in self.models:
            assert self.call("get_model", {"model_id": mid}).is_error

    @invariant()
    def still_answers(self):
        result = self.call("list_blocks", {"query": "Gain"})
        assert not result.is_error, result.content[0].text
