"""Command line: ``python -m harness <scenario> [options]`` runs one scenario of
harness.scenarios.SCENARIOS and writes its report; ``reproduce`` runs them all;
``bench`` runs the speed benchmark (harness.bench, its own options).
"""
from __future__ import annotations

import argparse
import os
import sys

from .scenarios import SCENARIOS, by_name

REPRODUCE_EXAMPLES = ("python -m harness reproduce --quick --out quick --parts table1 pade",)


def _epilog(examples, outputs=""):
    return ("example" + ("s" if len(examples) > 1 else "") + ":\n" + "\n".join(f"  {e}" for e in examples)
            + (f"\n  -> {outputs}" if outputs else ""))


def _common(p, fmus):
    p.add_argument("--out", dest="out_dir", default="results", help="output folder (default: results)")
    if fmus:
        p.add_argument("--fmu-dir", default=None, help="folder of the built FMUs (default: build/fmus)")
    p.add_argument("--quick", action="store_true", help="the short form (seconds to a minute)")
    p.add_argument("--show", dest="show_plot", action="store_true", help="also show the figures in a window")
    p.add_argument("--quiet", dest="progress", action="store_false", help="no progress output")


def build_parser():
    """The argparse parser of ``python -m harness``: one subcommand per scenario, and reproduce."""
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="python -m harness", formatter_class=fmt,
                                     description="Reproduce the paper's tables and figures with the built FMUs.",
                                     epilog="run 'python -m harness <subcommand> --help' for its options and "
                                            "worked examples")
    sub = parser.add_subparsers(dest="command", required=True, metavar="subcommand")
    p = sub.add_parser("reproduce", help="every scenario into one folder, with report.md and report.html",
                       description="Run every scenario into one folder and write report.md and report.html. "
                                   "The main job, after python build/build.py: "
                                   "python -m harness reproduce --out results (its run time: README).",
                       epilog=_epilog(REPRODUCE_EXAMPLES, "quick/report.md, quick/report.html and every "
                                                          "scenario's files"), formatter_class=fmt)
    _common(p, fmus=True)
    p.add_argument("--parts", nargs="+", default=argparse.SUPPRESS, choices=[s.name for s in SCENARIOS],
                   help="only these scenarios (default: all but sweep, which runs only when named)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                   help="worker processes for the scenarios (default: 2, or 1 on a single CPU)")
    for s in SCENARIOS:
        p = sub.add_parser(s.name, help=s.help, description=s.description,
                           epilog=_epilog(s.examples, s.outputs), formatter_class=fmt)
        _common(p, s.fmus)
        s.options(p)
    return parser


def run(argv=None):
    """Parse argv and run the subcommand: (command, its Result); a scenario's report is written."""
    from .report import write_report

    args = vars(build_parser().parse_args(argv))
    command = args.pop("command")
    if "start_values" in args:
        args["start_values"] = dict(args["start_values"])
    if command == "reproduce":
        from .reproduce import run_reproduce

        return command, run_reproduce(**args)
    result = by_name(command).function()(**args)
    result.files += list(write_report(args["out_dir"], [result.section], title=result.section.title,
                                      name=f"{command}_report"))
    if args["progress"]:
        print(f"[{command}] {len(result.files)} files in {args['out_dir']} ({result.seconds:.1f} s)", flush=True)
    return command, result


def main(argv=None):
    """Run the subcommand of argv; the exit status (1 if a scenario of reproduce failed)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # harness.bench parses its own options
        from .bench import main as bench_main
        bench_main(argv[1:])
        return 0
    command, result = run(argv)
    failed = result.numbers.get("failed") if command == "reproduce" else None
    if failed:
        print("failed: " + "; ".join(f"{k}: {v}" for k, v in failed.items()), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except FileNotFoundError as exc:  # FMUs not built: the message says what to do
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
