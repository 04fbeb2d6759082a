"""The `jaxonomy` command line.

- `jaxonomy demo [--out DIR] [--transcript NAME]`: replay a bundled MCP session
  against the server in process, print each step's summary and write the
  plots as PNG files.
- `jaxonomy run model.json` (or `jaxonomy_cli run --model model.json`) `[--stop-time T] [--signals a.out_0 ...] [--plot FILE]`:
  simulate a model spec file and print a summary per signal.
- `jaxonomy transcripts`: list the bundled sessions.
- `jaxonomy mcp [--transport ...]`: run the MCP server (same as `jaxonomy-mcp`), so
  registry clients that launch a package by its name (`uvx jaxonomy mcp`) reach it.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Sequence

__all__ = ["main"]

DEFAULT_TRANSCRIPT = "pid_mass_spring_damper"


def _summary_line(outcome) -> str:
    data = outcome.structured or {}
    if outcome.is_error:
        return outcome.text.splitlines()[0] if outcome.text else "error"
    if outcome.tool in ("simulate",) and "signals" in data:
        parts = []
        for name, s in list(data["signals"].items())[:4]:
            extra = "".join(f", {k}={s[k]}" for k in ("overshoot_percent", "settling_time") if k in s)
            parts.append(f"{name}: final={s.get('final')}{extra}")
        events = f"; events {data['events']}" if data.get("events") else ""
        return f"{data.get('run_id')}: " + "; ".join(parts) + events + f" ({data.get('steps')} steps)"
    if outcome.tool == "fit_parameters":
        return (f"fitted {data.get('parameters')}, loss {data.get('loss_initial')} -> {data.get('loss_final')} in "
                f"{data.get('iterations')} iterations ({data.get('simulations')} simulations)")
    if outcome.tool == "linearize":
        eig = ", ".join(f"{e['real']}{e['imag']:+}j" for e in data.get("eigenvalues", []))
        return f"eigenvalues {eig}; stable={data.get('stable')}"
    if outcome.tool == "sweep":
        return f"{len(data.get('rows', []))} values of {data.get('parameter')}"
    text = outcome.text.replace("\n", " ")
    return text if len(text) <= 160 else text[:157] + "..."


def _demo(args: argparse.Namespace) -> int:
    import anyio
    from mcp import Client

    from mcp_server import build_server
    from mcp_server.transcripts import TRANSCRIPTS_DIR, load_transcript, replay

    path = pathlib.Path(args.transcript)
    if not path.exists():
        path = TRANSCRIPTS_DIR / f"{args.transcript}.jsonl"
    if not path.exists():
        names = ", ".join(p.stem for p in sorted(TRANSCRIPTS_DIR.glob("*.jsonl")))
        print(f"no transcript '{args.transcript}'; bundled: {names}", file=sys.stderr)
        return 2
    transcript = load_transcript(path)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"{transcript.title}\n{transcript.description}\n")
    failures = 0

    def show(outcome) -> None:
        nonlocal failures
        mark = "ok " if not outcome.failures else "FAIL"
        note = f"  ({outcome.note})" if outcome.note else ""
        print(f"[{outcome.index:2d}] {mark} {outcome.tool}{note}\n      {_summary_line(outcome)}")
        for k, png in enumerate(outcome.images):
            file = out / f"{transcript.name}_{outcome.index:02d}_{outcome.tool}{'_' + str(k) if k else ''}.png"
            file.write_bytes(png)
            print(f"      plot: {file}")
        for failure in outcome.failures:
            print(f"      check failed: {failure}")
        failures += len(outcome.failures)

    async def run() -> None:
        async with Client(build_server()) as client:
            await replay(client.call_tool, transcript, show)

    anyio.run(run)
    print(f"\n{len(transcript.steps)} steps, {failures} failed checks")
    return 1 if failures else 0


def _run(args: argparse.Namespace) -> int:
    from jaxonomy.framework.errors import JaxonomyError
    from jaxonomy.models.spec import ModelSpec
    from jaxonomy.models.validate import validate_spec
    from mcp_server.errors import ToolError
    from mcp_server.limits import Limits
    from mcp_server.operations import simulate_op
    from mcp_server.plots import line_plot
    from mcp_server.tools._common import simulate_request
    from mcp_server.tools.simulate import summaries_of

    model_path = args.model_option or args.model
    if not model_path:
        print("give the model spec file: jaxonomy run model.json (or --model model.json)", file=sys.stderr)
        return 2
    try:
        spec = ModelSpec.model_validate_json(pathlib.Path(model_path).read_text())
    except (OSError, ValueError) as exc:
        print(f"cannot read {model_path}: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    problems = validate_spec(spec)
    if problems:
        for p in problems:
            print(f"problem: {p.message}; fix: {p.fix}", file=sys.stderr)
        return 1
    stop = args.stop_time or spec.stop_time
    request = simulate_request(Limits.from_env(), {"stop_time": stop, "signals": args.signals})
    try:
        out = simulate_op(spec.model_dump(mode="json"), request)
    except (ToolError, JaxonomyError) as exc:
        print(f"simulation failed: {exc}", file=sys.stderr)
        return 1
    print(f"{spec.name}: simulated 0 to {stop:g} s in {out['wall_time_s']:.2f} s, "
          f"{out['steps']} steps, events {out['event_counts'] or 'none'}")
    summaries = summaries_of(out["time"], out["outputs"])
    for name, summary in summaries.items():
        print(f"  {name}: " + ", ".join(f"{k}={v}" for k, v in summary.model_dump(exclude_none=True).items()))
    if args.plot:
        series = [(n, out["time"], v) for n, v in out["outputs"].items()]
        pathlib.Path(args.plot).write_bytes(line_plot(series, spec.name))
        print(f"plot: {args.plot}")
    if args.json:
        print(json.dumps({n: s.model_dump(exclude_none=True) for n, s in summaries.items()}))
    return 0


def _transcripts(_args: argparse.Namespace) -> int:
    from mcp_server.transcripts import bundled_transcripts, load_transcript

    for path in bundled_transcripts():
        t = load_transcript(path)
        print(f"{t.name:28s} {t.title}")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxonomy", description="Jaxonomy: simulate hybrid dynamical systems.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="replay a bundled MCP session in process and write its plots")
    demo.add_argument("--out", default="jaxonomy-demo", help="folder for the PNG plots (default ./jaxonomy-demo)")
    demo.add_argument("--transcript", default=DEFAULT_TRANSCRIPT,
                      help=f"bundled transcript name or a .jsonl path (default {DEFAULT_TRANSCRIPT})")
    demo.set_defaults(func=_demo)
    run = sub.add_parser("run", help="simulate a model spec (JSON) and print signal summaries")
    run.add_argument("model", nargs="?", default=None,
                     help="model spec file, as written by export_model(format='json')")
    run.add_argument("--model", dest="model_option", default=None, help="the model spec file (same as the "
                     "positional argument)")
    run.add_argument("--stop-time", type=float, default=None, help="end time (default: the model's stop_time)")
    run.add_argument("--signals", nargs="*", default=None, help="signals 'block.port' (default: every output)")
    run.add_argument("--plot", default=None, help="write a PNG plot to this file")
    run.add_argument("--json", action="store_true", help="also print the summaries as JSON")
    run.set_defaults(func=_run)
    listing = sub.add_parser("transcripts", help="list the bundled MCP sessions")
    listing.set_defaults(func=_transcripts)
    sub.add_parser("mcp", help="run the MCP server (stdio by default; see jaxonomy mcp --help)", add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["mcp"]:  # everything after 'mcp' belongs to the server's own parser
        from mcp_server.__main__ import main as serve

        return serve(argv[1:])
    args = _parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
