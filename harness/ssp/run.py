"""Run the LinkageDrive .ssp with our master (every binding applied, iterative coupling by default)
and with libcosim, and compare them: libcosim cannot iterate, so both run in Jacobi ordering with
the ``motor_flywheel`` set laid over, our row k (t0 + k·h) against libcosim's row k − 1.
"""
from __future__ import annotations

import math
import os
import tempfile
import time as _time
import zipfile
from pathlib import Path

import numpy as np

from .. import plots
from ..coupling import METHODS as ITERATIVE_METHODS, CouplingMaster
from ..report import Result, Section, start
from ..results import write_csv
from .libcosim import libcosim_run
from .pack import pack_ssp
from .read import apply_parameter_set, read_ssv, read_system

__all__ = ["run_ssp", "compare_results", "default_ssp_path", "resolve_parameter_set", "OBSERVE"]

ROOT = Path(__file__).resolve().parents[2]
TOLERANCE = 1e-9  # agreement asked of the two masters in Jacobi ordering (relative)
#: The SSV set laid over for the comparison with libcosim (explicit Jacobi needs the flywheel).
COMPARISON_SET = "motor_flywheel"
EXPLICIT = ("jacobi", "gauss-seidel")

#: Every output connector of the SSD (what both masters record).
OBSERVE = ("motor.speed", "motor.angle", "motor.current", "motor.motor_torque",
           "linkage.crank_torque_mean", "linkage.crank_torque", "linkage.crank_angle", "linkage.rocker_angle",
           "linkage.coupler_mid_strain", "linkage.rocker_mid_strain",
           "linkage.coupler_mid_deflection", "linkage.rocker_mid_deflection")


def default_ssp_path() -> Path:
    """build/LinkageDrive.ssp of this checkout."""
    return ROOT / "build" / "LinkageDrive.ssp"


def resolve_parameter_set(ssp_path, parameter_set):
    """(label, parameters) from None, a set name (resources/<name>.ssv of the .ssp), an .ssv path or a dict."""
    if parameter_set is None:
        return None, {}
    if isinstance(parameter_set, dict):
        return "custom", dict(parameter_set)
    text = os.fspath(parameter_set)
    if os.path.isfile(text):
        return Path(text).stem, read_ssv(text)
    member = text if text.startswith("resources/") else f"resources/{Path(text).stem}.ssv"
    with zipfile.ZipFile(ssp_path) as zf:
        names = zf.namelist()
    if member not in names:
        sets = sorted(Path(n).stem for n in names if n.startswith("resources/") and n.endswith(".ssv"))
        raise ValueError(f"parameter_set must be an .ssv file or one of {sets}, got {parameter_set!r}")
    return Path(member).stem, read_ssv(ssp_path, member)


def _extract_fmus(ssp_path, system, folder) -> dict[str, Path]:
    paths = {}
    with zipfile.ZipFile(ssp_path) as zf:
        for c in system.components.values():
            target = Path(folder) / c.name / Path(c.source).name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(zf.read(c.source))
            paths[c.name] = target
    return paths


def run_with_master(ssp_path, system, algorithm: str, step: float, stop_time: float,
                    observe=OBSERVE, readback=None, time_resolution=None):
    """Our master on the system: (result, the `readback` names read after initialization, default every binding)."""
    with tempfile.TemporaryDirectory() as tmp:
        fmus = _extract_fmus(ssp_path, system, tmp)
        parameters = system.parameter_values()
        connections = [(c.start, c.end) for c in system.connections]
        order = system.master.order if system.master and system.master.order else None
        with CouplingMaster(fmus, connections, step, start_time=system.start_time, algorithm=algorithm,
                         order=order, parameters=parameters, stop_time=stop_time,
                         time_resolution=time_resolution) as master:
            master.initialize()
            names = list(readback) if readback is not None else list(parameters)
            values = {n: master.get(n) for n in names}
            result = master.run(stop_time, record=observe)
    return result, values


def compare_results(ours: np.ndarray, libcosim: np.ndarray, names=OBSERVE) -> dict:
    """Our row k against libcosim's row k − 1: rows, time_mismatch [s], max_abs and max_rel (against
    each variable's largest magnitude) per name, max_rel_overall and the worst name."""
    ours = ours[1:]
    n = min(ours.shape[0], libcosim.shape[0])
    ours, libcosim = ours[:n], libcosim[:n]
    out = {"rows": int(n), "time_mismatch": float(np.max(np.abs(ours["time"] - libcosim["time"]))),
           "max_abs": {}, "max_rel": {}}
    for name in names:
        d = float(np.max(np.abs(ours[name] - libcosim[name])))
        scale = float(np.max(np.abs(libcosim[name])))
        out["max_abs"][name] = d
        out["max_rel"][name] = d / scale if scale > 0 else (0.0 if d == 0 else math.inf)
    worst = max(out["max_rel"], key=out["max_rel"].get)
    out["worst"] = worst
    out["max_rel_overall"] = out["max_rel"][worst]
    return out


def _explanation(cmp: dict, step: float, t0: float, algorithm: str, gs_vs_jacobi: float | None,
                 cmp_ticks: dict | None = None) -> str:
    lines = [
        f"For the comparison both masters run the same .ssp in Jacobi ordering at h = {step:g} s: every "
        "component steps from t_k with the inputs of t_k, the outputs are exchanged after all have stepped.",
        f"Time grids: libcosim has no row at t0 = {t0:g} s (it initialises and takes the first step in "
        "one call); our row at t0 + k·h is compared with libcosim's k-th row "
        f"({cmp['rows']} rows, largest time mismatch {cmp['time_mismatch']:.1e} s).",
        f"Largest difference relative to each variable's range: {cmp['max_rel_overall']:.2e} "
        f"({cmp['worst']}); tolerance {TOLERANCE:g}: "
        + ("agree." if cmp["max_rel_overall"] <= TOLERANCE else "DISAGREE (see max_rel per variable)."),
    ]
    if cmp["max_rel_overall"] == 0.0:
        lines.append("The results are bit-identical.")
    elif cmp_ticks is not None:
        if cmp_ticks["max_rel_overall"] == 0.0:
            lines.append(
                "Cause of the remaining difference: the last bit of the time arguments. Our master passes "
                "t_k = t0 + k·h and h in double arithmetic; libcosim counts integer nanoseconds and passes "
                "t_k = (k·h_ns)/1e9 and h_k = t_k+1 − t_k, which differ from ours by one ulp at some k. "
                "The linkage's crank angle and its integrator's iteration see that ulp, and the lightly "
                "damped elastic motion carries it on. Re-run with libcosim's time arithmetic "
                "(CosimMaster(time_resolution=1e-9)), our master reproduces libcosim bit for bit "
                "(largest difference 0.0).")
        else:
            lines.append(
                f"With libcosim's time arithmetic the difference is {cmp_ticks['max_rel_overall']:.2e}: "
                "not only the time arguments differ (initialization or bindings; see max_rel per variable).")
    lines.append("SSD bindings: ours sets each one before initialization (read back after it); libcosim "
                 "applies the inline bindings itself and libcosim_run checks after the first step "
                 "that each arrived. The SSV set is laid over them in both (ours: apply_parameter_set; "
                 "libcosim: as initial values).")
    if gs_vs_jacobi is not None:
        lines.append(f"Our Gauss–Seidel run (the SSD's default ordering) differs from Jacobi by "
                     f"{gs_vs_jacobi:.2e} relative in motor.speed: that is the coupling error of the "
                     "ordering (first order in h), not a tool difference; libcosim offers Jacobi only.")
    lines.append("fmpy.ssp.simulate_ssp is not compared: it ignores the SSD's ParameterBindings and "
                 "DefaultExperiment and starts every connected input at 0.0 (docs/fmi.md).")
    return "\n".join(lines)


def run_ssp(out_dir="results", *, quick: bool = False, progress: bool = True, show_plot: bool = False,
            fmu_dir=None, ssp_path=None, parameter_set=None, algorithm: str = "iqn-ils",
            step: float | None = None, stop_time: float | None = None, libcosim: bool = True) -> Result:
    """The .ssp with our master and libcosim (options: ``ssp --help``; ssp_path None: packed from
    fmu_dir if given, else build/LinkageDrive.ssp). numbers: bindings and their readback, final
    values, comparison and comparison_libcosim_time_arithmetic (compare_results), agree, explanation."""
    out_dir, t_start = start(out_dir)
    if ssp_path is None:
        if fmu_dir is not None:  # the FMUs asked for, not a build/LinkageDrive.ssp of other FMUs
            ssp_path = pack_ssp(fmu_dir, out_dir / "LinkageDrive.ssp")
        elif default_ssp_path().is_file():
            ssp_path = default_ssp_path()
        else:
            ssp_path = pack_ssp(ROOT / "build" / "fmus", out_dir / "LinkageDrive.ssp")
    ssp_path = Path(ssp_path)
    if not ssp_path.is_file():
        raise FileNotFoundError(f"ssp_path: no such file {ssp_path}")
    label, params = resolve_parameter_set(ssp_path, parameter_set)
    system = read_system(ssp_path)
    if params:
        system = apply_parameter_set(system, params)
    step, stop_time = system.experiment(step, 0.1 if quick and stop_time is None else stop_time)
    if algorithm not in EXPLICIT + ITERATIVE_METHODS:
        raise ValueError(f"algorithm must be one of {ITERATIVE_METHODS + EXPLICIT}, got {algorithm!r}")

    bindings = system.parameter_values()
    reported, readback = run_with_master(ssp_path, system, algorithm, step, stop_time)
    bad = {n: (bindings[n], readback[n]) for n in bindings if readback[n] != bindings[n]
           and not (isinstance(bindings[n], float) and math.isclose(readback[n], bindings[n], rel_tol=1e-15))}
    result = {"ssp": str(ssp_path), "parameter_set": label, "parameters": {k: p.value for k, p in params.items()},
              "step": float(step), "stop_time": float(stop_time), "algorithm": algorithm,
              "bindings": bindings, "readback": readback, "bindings_ok": not bad, "bindings_wrong": bad,
              "files": []}
    result["final"] = {n: float(reported[n][-1]) for n in OBSERVE}

    tag = f"_{label}" if label else ""
    result["files"].append(write_csv(out_dir / f"ssp{tag}_{algorithm}.csv", reported))

    if libcosim:
        cparams = dict(params)
        if "motor.flywheel_inertia" not in cparams:
            cparams.update(resolve_parameter_set(ssp_path, COMPARISON_SET)[1])
        csystem = apply_parameter_set(system, cparams)
        result["comparison_parameters"] = {k: p.value for k, p in cparams.items()}
        jacobi, _ = run_with_master(ssp_path, csystem, "jacobi", step, stop_time, readback=())
        gs_diff = None
        if algorithm == "gauss-seidel" and "motor.flywheel_inertia" in params:  # same configuration
            scale = float(np.max(np.abs(jacobi["motor.speed"])))
            gs_diff = float(np.max(np.abs(reported["motor.speed"] - jacobi["motor.speed"]))) / scale
            result["gauss_seidel_vs_jacobi"] = gs_diff
        lc = libcosim_run(ssp_path, step_size=step, stop_time=stop_time, observe=OBSERVE, parameter_set=cparams)
        result["files"].append(write_csv(out_dir / f"ssp{tag}_libcosim.csv", lc))
        cmp = compare_results(jacobi, lc)
        ticks, _ = run_with_master(ssp_path, csystem, "jacobi", step, stop_time, readback=(),
                                   time_resolution=1e-9)
        cmp_ticks = compare_results(ticks, lc)
        result["comparison"] = cmp
        result["comparison_libcosim_time_arithmetic"] = cmp_ticks
        result["agree"] = bool(cmp["max_rel_overall"] <= TOLERANCE and cmp["time_mismatch"] < 1e-12)
        result["explanation"] = _explanation(cmp, step, system.start_time, algorithm, gs_diff, cmp_ticks)
        fw = cparams["motor.flywheel_inertia"].value
        result["explanation"] += (
            f"\nThe comparison runs with motor.flywheel_inertia = {fw:g} kg.m²"
            + ("" if "motor.flywheel_inertia" in params else f" (the {COMPARISON_SET} set laid over)")
            + ": libcosim cannot iterate (its fixed-step master takes each step once and never restores an "
            "FMU state), and explicit coupling of the motor as specified (no flywheel) with the linkage "
            "diverges. "
            + (f"Our master's reported run couples iteratively ({algorithm}, harness.coupling: every macro step "
               "retaken from the FMU states saved at its start until the connected values agree), with the "
               "motor as the chosen set gives it." if algorithm in ITERATIVE_METHODS else ""))
        result["files"].append(plots.ssp_masters_figure(out_dir / f"ssp{tag}_masters.png", jacobi, lc, label,
                                                        show_plot))
        result["jacobi_final"] = {n: float(jacobi[n][-1]) for n in OBSERVE}
    result["seconds"] = _time.perf_counter() - t_start
    return Result(_section(result), result, result["files"], result["seconds"])


def _section(r: dict) -> Section:
    sec = Section("SSP system LinkageDrive.ssp (our master and libcosim)")
    sec.text(f"Parameter set: {r['parameter_set'] or 'the SSD bindings only'}; h = {r['step']:g} s, "
             f"{r['stop_time']:g} s, our master's reported run: {r['algorithm']}. Bindings "
             + ("all read back from the running FMUs as bound." if r["bindings_ok"]
                else f"NOT as bound: {r['bindings_wrong']}."))
    sec.table(["variable", "value at the end"], [[n, f"{v:.6g}"] for n, v in r["final"].items()],
              "Final values of every output connector")
    if "comparison" in r:
        for line in r["explanation"].split("\n"):
            sec.text(line)
        c, ct = r["comparison"], r["comparison_libcosim_time_arithmetic"]
        sec.table(["variable", "max |ours − libcosim| / max |libcosim|", "with libcosim's time arithmetic"],
                  [[n, f"{c['max_rel'][n]:.2e}", f"{ct['max_rel'][n]:.2e}"] for n in c["max_rel"]],
                  f"Our master against libcosim, Jacobi, {c['rows']} rows")
    for f in r["files"]:
        if str(f).endswith(".png"):
            sec.figure(f, "Our master against libcosim on the .ssp (Jacobi)")
    return sec

