"""The scenarios of the harness, one entry each: ``run_x(out_dir, *, quick=False, progress=True,
show_plot=False, [fmu_dir,] ...) -> harness.report.Result``, its options (plain argparse; an option
not given leaves the function's default) and the examples its ``--help`` prints (the tests run each).
"""
from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass
from typing import Callable

__all__ = ["Scenario", "SCENARIOS", "by_name"]


@dataclass(frozen=True)
class Scenario:
    name: str
    target: str  # "module:function"
    help: str
    description: str
    options: Callable[[argparse.ArgumentParser], None] = lambda p: None
    examples: tuple[str, ...] = ()
    fmus: bool = True  # takes fmu_dir
    outputs: str = ""  # what the examples write (shown under the examples)

    def function(self):
        module, _, name = self.target.partition(":")
        return getattr(importlib.import_module(module), name)


def _option(p, flag, help, **kw):
    """An option whose absence leaves the function's default (default=SUPPRESS); dest from the flag."""
    p.add_argument(flag, default=argparse.SUPPRESS, help=help.replace("%", "%%"), **kw)


def _name_value(text):
    """NAME=VALUE -> (name, number or text)."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    for convert in (int, float, str.strip):
        try:
            return name.strip(), convert(value)
        except ValueError:
            pass


def _case(text):
    """MODEL:READING -> (int, int)."""
    try:
        m, r = text.split(":")
        return int(m), int(r)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected DAMPING_MODEL:DAMPING_READING such as 1:0, got {text!r}")


def _set_option(p, example):
    p.add_argument("--set", dest="start_values", action="append", type=_name_value, metavar="NAME=VALUE",
                   default=argparse.SUPPRESS, help=f"further FMU parameter, e.g. --set {example} (repeatable)")


def _pade(p):
    _option(p, "--crank-angles", "crank angles [deg] (default 0 90 180 270; quick 0 180)",
            nargs="+", type=float)
    _option(p, "--dts", "steps dt [s] (default: the FMU's internal_step and 1e-5 1e-4 1e-3)",
            nargs="+", type=float)
    _option(p, "--q", "Padé degrees (default 1 … 8)", dest="q_values", nargs="+", type=int)
    _option(p, "--rocker-height", "rocker height [m] (default 0.002)", type=float)
    _option(p, "--internal-step", "the FMU's internal_step [s] (default: read from ElasticLinkage.fmu)",
            type=float)


def _cantilever(p):
    _option(p, "--loads", "tip loads P [N] among Table 1's 0.8 1.0 1.2 1.4 1.6 (default 1.6; quick 0.8)",
            nargs="+", type=float)
    _option(p, "--stop-time", "simulated time [s] (default 1.2; quick 0.3)", type=float)
    _option(p, "--output-interval", "communication step [s] (default 2.5e-4)", type=float)
    _option(p, "--models", "damping_model numbers of Fig. 3 (0 linear, 1 parabolic, 2 exponential, 3 "
            "identified; default 0 1 2)", nargs="+", type=int)
    _option(p, "--identify", "DAMPING_MODEL:DAMPING_READING cases whose loss factor is re-identified "
            "(default 1:0 1:1 3:0 3:1; quick 1:0; no value: skip)",
            nargs="*", type=_case, metavar="MODEL:READING")
    _option(p, "--window", "± periods of the local decay fit at Table 1's strains (default 3)", type=float)
    _set_option(p, "elements=10")


def _fourbar(p):
    _option(p, "--heights", "rocker heights [m] (default 0.0015 0.002 0.0025; quick 0.002)",
            nargs="+", type=float)
    _option(p, "--damping-models", "rocker damping models, nonlinear first (default 1 0)",
            nargs="+", type=int)
    _option(p, "--rpm", "crank speed [1/min] (default 200)", type=float)
    _option(p, "--revolutions", "revolutions simulated, the last is analysed (default 3; quick 2)", type=int)
    _option(p, "--output-interval", "communication step [s] (default 1e-3)", type=float)
    _set_option(p, "internal_step=1e-3")


def _cosim(p):
    _option(p, "--voltage", "motor supply [V] (default: the DcMotor FMU's start value)", type=float)
    _option(p, "--stop-time", "run-up length [s] (default 0.6; quick 0.35)", type=float)
    _option(p, "--step", "communication step of the run-up [s] (default 1e-3)", type=float)
    _option(p, "--algorithm", "coupling of the run-up: iterative (iqn-ils, default; aitken, newton, fixed-point) "
            "with the motor as specified, or explicit (gauss-seidel, jacobi) with the flywheel they need",
            choices=("iqn-ils", "aitken", "newton", "fixed-point", "gauss-seidel", "jacobi"))
    _option(p, "--flywheel-inertia", "motor flywheel of the run-up [kg.m2] (default 0 iterative, 0.15 explicit)",
            type=float)
    _option(p, "--crank-motion", "crank speed handed to the linkage over each step of the run-up: hermite (the "
            "cubic through speed and acceleration at both points, default of the iterative algorithms), quintic "
            "(through their rate too) or linear (the explicit ones' only choice); docs/fmi.md, The crank motion "
            "within a step", choices=("linear", "hermite", "quintic"))
    _option(p, "--substeps", "internal steps of the linkage per communication step of the run-up (default 4 "
            "with hermite and quintic, else the linkage's own internal_step)", type=int)
    _option(p, "--steps", "communication steps of the coupling study [s] (default 1e-4 2e-4 5e-4 1e-3 2e-3)",
            nargs="+", type=float)
    _option(p, "--error-window", "length of the coupling study [s] (default 0.04)", type=float)
    _option(p, "--references", "monolithic references of the explicit schemes (default physical)",
            nargs="+", choices=("physical", "zero_order_hold"))
    _option(p, "--stability-flywheels", "flywheel inertias [kg.m2] of the explicit schemes' stability study "
            "(default none; e.g. 0 0.15)", nargs="*", type=float)
    _option(p, "--study", "also the long step study: run-up and 3 s steady running at 0.1 ... 5 ms, every scheme, "
            "against the monolithic reference (hours on a shared 2-core machine)", dest="long_study",
            action="store_true")
    _option(p, "--study-cache", "folder that keeps the step study's runs (a study resumes from it)")


def _ssp(p):
    _option(p, "--ssp", "the .ssp (default build/LinkageDrive.ssp, packed if missing)", dest="ssp_path")
    _option(p, "--parameter-set", "an SSV set of the .ssp (rocker_h1p5, rocker_h2p0, rocker_h2p5, "
            "damping_linear, damping_parabolic, damping_exponential, damping_identified, motor_flywheel) or an "
            ".ssv file")
    _option(p, "--algorithm", "coupling of our master's reported run: iterative (iqn-ils, default; aitken, "
            "newton, fixed-point) or explicit (jacobi, gauss-seidel; they need a flywheel, e.g. --parameter-set "
            "motor_flywheel)", choices=("iqn-ils", "aitken", "newton", "fixed-point", "jacobi", "gauss-seidel"))
    _option(p, "--step", "communication step [s] (default: the SSD's annotation)", type=float)
    _option(p, "--stop-time", "[s] (default: the SSD's DefaultExperiment; quick 0.1)", type=float)
    _option(p, "--no-libcosim", "do not run libcosim for the comparison",
            dest="libcosim", action="store_false")


def _on_off(text):
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got {text!r}")
    return text == "on"


def _sweep(p):
    _option(p, "--grid", "base grid: default (the README's run) or full (every model and reading with and "
            "without geometric stiffness, 360 steps per revolution); the options below replace its entries",
            choices=("default", "full"))
    _option(p, "--rpm-min", "lowest crank speed [1/min] (default 50)", type=float)
    _option(p, "--rpm-max", "highest crank speed [1/min] (default 1000)", type=float)
    _option(p, "--rpm-step", "coarse crank-speed step [1/min] (default 25)", type=float)
    _option(p, "--heights", "rocker heights [m] with every model (default 0.0015 0.002 0.0025)",
            nargs="+", type=float)
    _option(p, "--models", "DAMPING_MODEL:DAMPING_READING pairs (default 0:0 1:0 2:0 3:0 1:1)",
            nargs="+", type=_case, metavar="MODEL:READING")
    _option(p, "--stiffening", "geometric stiffness of the axial forces (default on off)",
            nargs="+", type=_on_off, metavar="on|off")
    _option(p, "--classic-models", "models with stiffening off (default 0:0 1:0)",
            nargs="+", type=_case, metavar="MODEL:READING")
    _option(p, "--continuous-heights", "further rocker heights [m] for the maps, stiffening on (default "
            "0.0015 … 0.0025 every 0.1 mm; no value: none)", nargs="*", type=float)
    _option(p, "--continuous-models", "models of those heights (default 0:0 1:0)",
            nargs="*", type=_case, metavar="MODEL:READING")
    _option(p, "--steps-per-rev", "integrator steps per crank revolution (default 180)", type=int)
    _option(p, "--refine-rounds", "refinement rounds (default 5; 0: the coarse grid only)", type=int)
    _option(p, "--boundary-resolution", "stability boundaries bisected down to [1/min] (default 2)",
            type=float)
    _option(p, "--peak-resolution", "strain peaks refined down to [1/min] (default 5)", type=float)
    _option(p, "--engine", "core (shooting, default) or fmu (ElasticLinkage through fmpy)",
            choices=("core", "fmu"))
    _option(p, "--scheduler", "address of an existing Dask scheduler (default: a LocalCluster)")
    _option(p, "--workers", "LocalCluster worker processes (default: the CPU count)", type=int)
    _set_option(p, "elements_per_link=2")


SCENARIOS = [
    Scenario("table1", "harness.table1:run_table1", "Table 1, Fig. 1, Table 2: fits, residuals, δs",
             "Table 1 data, both fits with residuals, the δs and Eq. (2)/(3) against the printed numbers; "
             "Fig. 1.", examples=("python -m harness table1 --out results",), fmus=False,
             outputs="results/table1_fits.csv, table1_coefficients.csv, table1_fig1.png, table1_report.md"),
    Scenario("pade", "harness.pade_study:run_pade",
             "Table 3: Padé bound and measured error on the four-bar's matrices",
             "Table 3 (q, bound, printed δ) and the error of expm_pade on the four-bar's step matrices "
             "against scipy.linalg.expm.", _pade,
             ("python -m harness pade --out results --crank-angles 0 90 --dts 1e-4 1e-3",),
             outputs="results/pade_table3.csv (q, bound, printed δ, measured error), pade_errors.csv, "
                     "pade_table3.png"),
    Scenario("cantilever", "harness.cantilever:run_cantilever",
             "Fig. 3: release test, envelopes, re-identified loss factor",
             "DampedCantilever FMU released from P: root strain and decay envelopes of the damping models "
             "(Fig. 3), and the loss factor re-identified from the decay against Table 1 and Eq. (2).",
             _cantilever,
             ("python -m harness cantilever --out results --quick",
              "python -m harness cantilever --out results --loads 1.2 --stop-time 0.3 --models 0 1 "
              "--identify 3:0 --set elements=8"),
             outputs="results/cantilever_P<load>_<model>.csv (time, root_strain, tip_displacement), "
                     "cantilever_fig3_P<load>.png, cantilever_loss_factor.png, cantilever_loss_factor_table1.csv"),
    Scenario("fourbar", "harness.fourbar:run_fourbar", "Fig. 5: steady-state strains of coupler and rocker",
             "ElasticLinkage FMU at constant crank speed: last full revolution of the coupler and rocker mid "
             "strains, nonlinear against linear damping.", _fourbar,
             ("python -m harness fourbar --out results --quick",
              "python -m harness fourbar --out results --heights 0.0025 --revolutions 2 --damping-models 2 0 "
              "--set internal_step=2e-4"),
             outputs="results/fourbar_h<h>mm_<model>.csv (time and every output), fourbar_fig5_h<h>mm.png, "
                     "fourbar_peak_to_peak.csv"),
    Scenario("cosim", "harness.cosim:run_cosim", "motor–linkage co-simulation: run-up, coupling error, stability",
             "DcMotor.fmu drives ElasticLinkage.fmu on our master: run-up from rest (the motor as specified, "
             "iterative coupling with FMU-state rollback), coupling error against the monolithic reference per "
             "scheme and step (explicit schemes with the crank-shaft flywheel they need), on request their "
             "stability against the flywheel.",
             _cosim, ("python -m harness cosim --out results --quick",),
             outputs="results/cosim_runup.csv, cosim_coupling_error.csv, cosim_runup_time.png, "
                     "cosim_coupling_error.png, …"),
    Scenario("ssp", "harness.ssp.run:run_ssp", "the LinkageDrive SSP with our master and libcosim",
             "The LinkageDrive .ssp with an SSV parameter set, run by our master (every binding applied) and "
             "by libcosim, compared in Jacobi ordering (libcosim cannot iterate: the comparison runs with the "
             "motor_flywheel set laid over).", _ssp,
             ("python -m harness ssp --out results --quick --parameter-set rocker_h2p0",),
             outputs="results/ssp_<set>_<algorithm>.csv, ssp_<set>_libcosim.csv, ssp_<set>_masters.png"),
    Scenario("sweep", "harness.sweep:run_sweep_scenario",
             "speed and design sweep on Dask: periodic steady state, Floquet stability, damping models",
             "Crank speed x rocker height x damping model x reading x geometric stiffness: steady state by "
             "shooting, stability by Floquet multipliers, refined at stability boundaries and strain peaks; "
             "resumes an interrupted run (harness/sweep.py).", _sweep,
             ("python -m harness sweep --out results --quick --workers 2",
              "python -m harness sweep --out results --rpm-min 300 --rpm-max 500 --rpm-step 100 --heights 0.002 "
              "--models 0:0 1:0 --stiffening on --continuous-heights --steps-per-rev 60 --refine-rounds 1 "
              "--boundary-resolution 50 --workers 1"),
             outputs="results/sweep_rows.csv, sweep.csv, sweep_resonance.png, sweep_findings.md"),
]


def by_name(name: str) -> Scenario:
    found = [s for s in SCENARIOS if s.name == name]
    if not found:
        raise KeyError(f"no scenario {name!r}; scenarios: {[s.name for s in SCENARIOS]}")
    return found[0]
