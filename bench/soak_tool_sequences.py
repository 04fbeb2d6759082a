"""Soak: random tool sequences against the in-memory server until about 10,000 calls were made.

    .venv/bin/python bench/soak_tool_sequences.py --calls 10000 [--simulate] [--seed 1]

Runs the Hypothesis state machine of tests/security/tool_sequences.py (no crash but ToolError,
failed calls leave every model unchanged, list_blocks answers after each step) with many
examples; --simulate adds simulate calls (slow: each new structure compiles). Prints the number
of calls made and the first failure, if any.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "security"))
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10_000)
    parser.add_argument("--simulate", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from hypothesis import HealthCheck, settings, seed
    from hypothesis.stateful import run_state_machine_as_test

    from tool_sequences import ToolSequences

    class Counted(ToolSequences):
        simulate = args.simulate
        total = 0

        def teardown(self):
            Counted.total += self.calls
            super().teardown()

    start = time.monotonic()
    rounds = 0
    while Counted.total < args.calls:
        rounds += 1
        run = seed(args.seed + rounds)(lambda: run_state_machine_as_test(
            Counted, settings=settings(max_examples=20, stateful_step_count=40, deadline=None, database=None,
                                       suppress_health_check=list(HealthCheck))))
        run()
        print(f"{Counted.total} calls, {time.monotonic() - start:.0f} s", flush=True)
    print(f"done: {Counted.total} calls without a failure in {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
