"""tool_specs/ matches the live server (regenerate with `python -m mcp_server.specs`)."""

from __future__ import annotations

from mcp_server.specs import live_specs, written_specs


def test_tool_specs_have_not_drifted():
    live, written = live_specs(), written_specs()
    assert sorted(written) == sorted(live), "run `python -m mcp_server.specs` to regenerate tool_specs/"
    for name in live:
        assert written[name] == live[name], f"tool_specs/{name} drifted; run `python -m mcp_server.specs`"
    assert "blocks" in written["model_spec.schema.json"]["properties"]
