"""Random tool sequences (bounded for CI): see tool_sequences.py; the 10,000-call soak is bench/soak_tool_sequences.py."""

from __future__ import annotations

from hypothesis import HealthCheck, settings

from tool_sequences import ToolSequences

TestToolSequences = ToolSequences.TestCase
TestToolSequences.settings = settings(max_examples=4, stateful_step_count=10, deadline=None, derandomize=True,
                                      suppress_health_check=list(HealthCheck))
