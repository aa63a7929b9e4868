"""Command line: ``python -m harness <subcommand> [options]``; each subcommand forwards to one function.

    reproduce   harness.reproduce.run_reproduce    everything into one folder, with the report
    table1      harness.table1.run_table1          Table 1, Fig. 1, Table 2
    pade        harness.pade_study.run_pade        Table 3 and the measured Padé error
    cantilever  harness.cantilever.run_cantilever  Fig. 3 and the re-identified loss factor
    fourbar     harness.fourbar.run_fourbar        Fig. 5
    cosim       harness.cosim.run_cosim            motor–linkage co-simulation (if present)
    ssp         harness.ssp_run.run_ssp            the LinkageDrive SSP (if present)
    bench       harness.bench.main                 speed of the models and FMUs (its own options)
"""
from __future__ import annotations

import os

# The FMUs step small matrices (tens of DOFs): a multi-threaded BLAS only adds contention (measured:
# 2x slower on 2 cores). Set before numpy is imported; an explicit setting by the user wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import ast  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402

EXAMPLES = {
    "reproduce": """\
example:
  python build/build.py                      # once: build/fmus/*.fmu
  python -m harness reproduce --out results  # everything, then results/report.html
  python -m harness reproduce --quick --out quick --parts table1 pade fourbar""",
    "table1": """\
example:
  python -m harness table1 --out results
  -> results/table1_fits.csv, table1_coefficients.csv, table1_fig1.png, report.md, report.html""",
    "pade": """\
example:
  python -m harness pade --out results --crank-angles 0 90 180 270 --dts 1e-5 1e-4 1e-3
  -> results/pade_table3.csv (q, bound, printed δ, measured error), pade_errors.csv, pade_table3.png""",
    "cantilever": """\
example:
  python -m harness cantilever --out results --loads 1.6 --stop-time 1.2
  python -m harness cantilever --loads 0.8 1.2 1.6 --models 0 1 2 --identify 1:0 1:1 3:0 \\
      --set elements=10 --set internal_step=2.5e-4
  -> results/cantilever_P1.6_<model>.csv (time, root_strain, tip_displacement),
     cantilever_fig3_P1.6.png, cantilever_loss_factor.png, cantilever_loss_factor_table1.csv""",
    "fourbar": """\
example:
  python -m harness fourbar --out results --rpm 200 --heights 0.0015 0.002 0.0025 --damping-models 1 0
  python -m harness fourbar --heights 0.002 --revolutions 2 --set internal_step=1e-3
  -> results/fourbar_h2mm_parabolic.csv (time and every output), fourbar_fig5_h2mm.png,
     fourbar_peak_to_peak.csv""",
    "cosim": [("stop_time", "2.0"), ("step", "5e-4"), ("algorithm", "jacobi")],
    "ssp": [("parameter_set", "rocker_2mm"), ("algorithm", "jacobi"), ("step", "5e-4")],
}


def _literal(text):
    """A Python literal from text (1e-3, 2, True, 'x', (1, 2)), else the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _pairs(items, what):
    """{name: value} from NAME=VALUE strings."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise SystemExit(f"error: {what} must be NAME=VALUE, got {item!r}")
        out[name.strip()] = _literal(value.strip())
    return out


def _case(text):
    """MODEL:READING -> (int, int)."""
    try:
        m, r = text.split(":")
        return int(m), int(r)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected DAMPING_MODEL:DAMPING_READING such as 1:0, got {text!r}")


def _common(p, fmu=True):
    p.add_argument("--out", dest="out_dir", default="results", help="output folder (default: results)")
    if fmu:
        p.add_argument("--fmu-dir", default=None, help="folder of the built FMUs (default: build/fmus)")
    p.add_argument("--show", dest="show_plot", action="store_true", help="also show the figures in a window")
    p.add_argument("--quiet", dest="verbose", action="store_false", help="no progress output")


_HANDLED = ("out_dir", "show_plot", "fmu_dir", "progress", "verbose", "write_report_files")


def _optional_epilog(part, func, reason):
    """Epilog of cosim/ssp: a worked example from the target's parameters, and its signature and doc."""
    if func is None:
        return (f"example:\n  python -m harness {part} --out results\n\n"
                f"not available yet: {reason}")
    sig = inspect.signature(func)
    opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in EXAMPLES[part] if k in sig.parameters)
    doc = inspect.getdoc(func) or ""
    return (f"example:\n  python -m harness {part} --out results {opts}".rstrip()
            + f"\n\nforwards to {func.__module__}.{func.__name__}{sig}\n\n" + textwrap.indent(doc, "  "))


def _add_signature_options(p, func):
    """One option per parameter of func (default=SUPPRESS: the function's default applies)."""
    doc = [ln.strip() for ln in (inspect.getdoc(func) or "").splitlines()]
    for name, par in inspect.signature(func).parameters.items():
        if name in _HANDLED or par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD):
            continue
        flag, d = f"--{name.replace('_', '-')}", par.default
        line = next((ln for ln in doc if ln.startswith(name + " ") or ln.startswith(name + ":")
                     or ln.startswith(name + ",")), "")
        text = " ".join(x for x in (line, "" if d is inspect.Parameter.empty else
                                    f"(default: {_fmt_default(d)})") if x)
        kw = {"dest": name, "default": argparse.SUPPRESS, "help": text.replace("%", "%%")}
        if isinstance(d, bool):
            kw["action"] = argparse.BooleanOptionalAction
        elif isinstance(d, (tuple, list)):
            kw.update(nargs="+", type=type(d[0]) if d and isinstance(d[0], (int, float, str)) else _literal)
        elif isinstance(d, (int, float, str)):
            kw["type"] = type(d)
        else:
            kw["type"] = _literal
        p.add_argument(flag, **kw)


def _defaults(module, func):
    """{parameter: default} of harness.<module>.<func>: the defaults live in the functions only."""
    import importlib
    f = getattr(importlib.import_module(f"harness.{module}"), func)
    return {k: v.default for k, v in inspect.signature(f).parameters.items()
            if v.default is not inspect.Parameter.empty}


def _fmt_default(v):
    """A default as the user would type it."""
    if isinstance(v, (list, tuple, range)):
        return " ".join(":".join(map(str, x)) if isinstance(x, tuple) else f"{x:g}" if isinstance(x, float)
                        else str(x) for x in v) or "(none)"
    return f"{v:g}" if isinstance(v, float) else str(v)


class _Adder:
    """add_argument with default=SUPPRESS (the function's default applies) and that default in the help."""

    def __init__(self, parser, defaults):
        self.parser, self.defaults = parser, defaults

    def __call__(self, flag, dest, help, **kw):
        d = self.defaults.get(dest, None)
        suffix = f" (default: {_fmt_default(d)})" if dest in self.defaults and d is not None else ""
        self.parser.add_argument(flag, dest=dest, default=argparse.SUPPRESS, help=help + suffix, **kw)


def build_parser():
    """The argparse parser of ``python -m harness``."""
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="python -m harness", formatter_class=fmt,
                                     description="Reproduce the paper's tables and figures with the built FMUs.",
                                     epilog="run 'python -m harness <subcommand> --help' for its options and "
                                            "a worked example")
    sub = parser.add_subparsers(dest="command", required=True, metavar="subcommand")

    p = sub.add_parser("reproduce", help="everything into one folder, with report.md and report.html",
                       description="Run every part (table1, pade, cantilever, fourbar, cosim, ssp) into one "
                                   "folder and write report.md and report.html.",
                       epilog=EXAMPLES["reproduce"], formatter_class=fmt)
    _common(p)
    add = _Adder(p, _defaults("reproduce", "run_reproduce"))
    add("--quick", "quick", "short forms of every part", action="store_true")
    add("--parts", "parts", "only these parts", nargs="+",
        choices=["table1", "pade", "cantilever", "fourbar", "cosim", "ssp"])

    p = sub.add_parser("table1", help="Table 1, Fig. 1, Table 2: fits, residuals, δs",
                       description="Table 1 data, both fits with residuals, the δs and Eq. (2)/(3) against "
                                   "the printed numbers; Fig. 1.",
                       epilog=EXAMPLES["table1"], formatter_class=fmt)
    _common(p, fmu=False)

    p = sub.add_parser("pade", help="Table 3: Padé bound and measured error on the four-bar's matrices",
                       description="Table 3 (q, bound, printed δ) and the error of expm_pade on the four-bar's "
                                   "step matrices against scipy.linalg.expm.",
                       epilog=EXAMPLES["pade"], formatter_class=fmt)
    _common(p)
    add = _Adder(p, _defaults("pade_study", "run_pade"))
    add("--crank-angles", "crank_angles", "crank angles [deg]", nargs="+", type=float)
    add("--dts", "dts", "steps dt [s] (none given: the FMU's internal_step and 1e-5 1e-4 1e-3)",
        nargs="+", type=float)
    add("--q", "q_values", "Padé degrees", nargs="+", type=int)
    add("--rocker-height", "rocker_height", "rocker height [m]", type=float)
    add("--internal-step", "internal_step", "the FMU's internal_step [s] (none given: read from "
        "ElasticLinkage.fmu)", type=float)

    p = sub.add_parser("cantilever", help="Fig. 3: release test, envelopes, re-identified loss factor",
                       description="DampedCantilever FMU released from P: root strain and decay envelopes of "
                                   "the damping models (Fig. 3), and the loss factor re-identified from the "
                                   "decay against Table 1 and Eq. (2).",
                       epilog=EXAMPLES["cantilever"], formatter_class=fmt)
    _common(p)
    add = _Adder(p, _defaults("cantilever", "run_cantilever"))
    add("--loads", "loads", "tip loads P [N] among Table 1's 0.8 1.0 1.2 1.4 1.6", nargs="+", type=float)
    add("--stop-time", "stop_time", "simulated time [s]", type=float)
    add("--output-interval", "output_interval", "communication step [s]", type=float)
    add("--models", "models", "damping_model numbers of Fig. 3 (0 linear, 1 parabolic, 2 exponential, "
        "3 identified)", nargs="+", type=int)
    add("--identify", "identify", "DAMPING_MODEL:DAMPING_READING cases whose loss factor is re-identified "
        "(no value: skip)", nargs="*", type=_case, metavar="MODEL:READING")
    add("--window", "window", "± periods of the local decay fit at Table 1's strains", type=float)
    p.add_argument("--set", dest="start_values", action="append", metavar="NAME=VALUE", default=argparse.SUPPRESS,
                   help="further FMU parameter, e.g. --set elements=10 (repeatable)")

    p = sub.add_parser("fourbar", help="Fig. 5: steady-state strains of coupler and rocker",
                       description="ElasticLinkage FMU at constant crank speed: last full revolution of the "
                                   "coupler and rocker mid strains, nonlinear against linear damping.",
                       epilog=EXAMPLES["fourbar"], formatter_class=fmt)
    _common(p)
    add = _Adder(p, _defaults("fourbar", "run_fourbar"))
    add("--heights", "heights", "rocker heights [m]", nargs="+", type=float)
    add("--damping-models", "damping_models", "rocker damping models, nonlinear first", nargs="+", type=int)
    add("--rpm", "rpm", "crank speed [1/min]", type=float)
    add("--revolutions", "revolutions", "revolutions simulated (the last is analysed)", type=int)
    add("--output-interval", "output_interval", "communication step [s]", type=float)
    p.add_argument("--set", dest="start_values", action="append", metavar="NAME=VALUE", default=argparse.SUPPRESS,
                   help="further FMU parameter, e.g. --set internal_step=1e-3 (repeatable)")

    from .reproduce import find_optional
    for part, helptext in (("cosim", "motor–linkage co-simulation (harness.cosim.run_cosim)"),
                           ("ssp", "the LinkageDrive SSP with our master (harness.ssp_run.run_ssp)")):
        func, reason = find_optional(part)
        p = sub.add_parser(part, help=helptext, description=helptext,
                           epilog=_optional_epilog(part, func, reason), formatter_class=fmt)
        _common(p)
        if func is not None:
            _add_signature_options(p, func)
        p.add_argument("--param", dest="params", action="append", metavar="NAME=VALUE", default=[],
                       help="further keyword argument for the function, VALUE a Python literal (repeatable)")
    return parser


def main(argv=None):
    """Parse argv and run the subcommand; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # harness.bench parses its own options
        from .bench import main as bench_main
        bench_main(argv[1:])
        return 0
    args = vars(build_parser().parse_args(argv))
    cmd = args.pop("command")
    if cmd == "reproduce":
        from .reproduce import run_reproduce
        if "parts" in args:
            args["parts"] = tuple(args["parts"])
        res = run_reproduce(**args)
        if res["failed"]:
            print("failed: " + "; ".join(f"{k}: {v}" for k, v in res["failed"].items()), file=sys.stderr)
            return 1
        return 0
    if cmd == "table1":
        from .table1 import run_table1
        run_table1(**args)
    elif cmd == "pade":
        from .pade_study import run_pade
        run_pade(**args)
    elif cmd == "cantilever":
        from .cantilever import run_cantilever
        if "start_values" in args:
            args["start_values"] = _pairs(args["start_values"], "--set")
        if "identify" in args:
            args["identify"] = tuple(args["identify"])
        run_cantilever(**args)
    elif cmd == "fourbar":
        from .fourbar import run_fourbar
        if "start_values" in args:
            args["start_values"] = _pairs(args["start_values"], "--set")
        run_fourbar(**args)
    else:
        from .reproduce import call_optional, find_optional
        func, reason = find_optional(cmd)
        if func is None:
            print(f"error: python -m harness {cmd} is not available: {reason}", file=sys.stderr)
            return 2
        kwargs = _pairs(args.pop("params"), "--param")
        sig = inspect.signature(func)
        if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
            bad = sorted(set(kwargs) - set(sig.parameters))
            if bad:
                print(f"error: {func.__name__}{sig} takes no parameter(s) {bad}", file=sys.stderr)
                return 2
        args["progress"] = args["verbose"]
        args.update(kwargs)
        call_optional(func, **args)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except FileNotFoundError as exc:  # FMUs not built: the message says what to do
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
