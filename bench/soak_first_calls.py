"""Soak: start fresh `jaxonomy-mcp` processes and fire the first calls at once, many times.

    .venv/bin/python bench/soak_first_calls.py --runs 300 --timeout 120

Each run starts a server over stdio, sends initialize, create_model, add_block(PID),
add_block(Step), connect, simulate and ping without pausing, with a deadline on every answer,
and stops the server by PID. Prints hangs (a call without an answer before its deadline),
failures, and the median / max seconds of start-up and of the first simulate.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "security"))

from stdio_client import StdioServer, first_calls  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per answer before a hang is declared")
    parser.add_argument("--cold", action="store_true", help="no shared XLA cache: every run compiles")
    args = parser.parse_args()
    cache = tempfile.mkdtemp(prefix="soak_xla_")
    failures, starts, sims = [], [], []
    t0 = time.monotonic()
    for i in range(args.runs):
        extra = () if args.cold else ("--compile-cache", cache)
        with StdioServer(*extra) as server:
            try:
                times = first_calls(server, args.timeout)
                starts.append(times["initialize"])
                sims.append(times["simulate"])
            except AssertionError as exc:
                failures.append((i, str(exc)))
                print(f"run {i}: {exc}", flush=True)
            finally:
                server.stop()
        if (i + 1) % 10 == 0:
            print(f"{i + 1} runs, {len(failures)} failed, {time.monotonic() - t0:.0f} s", flush=True)
    print(f"runs {args.runs}  failed/hung {len(failures)}")
    if starts:
        print(f"start-up s: median {statistics.median(starts):.2f} max {max(starts):.2f}")
        print(f"first simulate s: median {statistics.median(sims):.2f} max {max(sims):.2f}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
