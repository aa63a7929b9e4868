"""Motor–linkage co-simulation (:mod:`harness.motor_linkage`) on :class:`harness.coupling.CouplingMaster`:
(a) the run-up from rest (by default the motor as specified, IQN-ILS), its last revolution against
the linkage alone at the mean speed; (b) the coupling error per scheme and step (explicit schemes
with the flywheel they need); (c) on request the flywheel stability and the step study
(:mod:`harness.cosim_studies`).
"""
from __future__ import annotations

import sys
import time as _time
from pathlib import Path

import numpy as np

from . import plots
from linkdamp.motor import EXPLICIT_COUPLING_FLYWHEEL_INERTIA

from .cosim_studies import (ALGORITHMS, DEFAULT_STEPS, STUDY_STEPS, coupling_error_figure, coupling_study,
                            flywheel_stability, iterations_figure, merge_studies, step_study)
from .coupling import METHODS, CouplingMaster
from .master import Progress
from .motor_linkage import constant_speed_run, cosimulate, crank_motion_coupling, inertia_margin, motor_parameters
from .report import Result, Section, start
from .results import rows_table, structured, write_csv
from .signals import steady_state, strains_by_angle

__all__ = ["run_cosim", "DEFAULT_SUBSTEPS"]

#: The linkage's internal steps per communication step of the iterative run-up with the cubic crank speed
#: (its internal_step = step / DEFAULT_SUBSTEPS).
DEFAULT_SUBSTEPS = 4


def run_cosim(out_dir="results", *, quick: bool = False, progress: bool = True, show_plot: bool = False,
              fmu_dir=None, voltage: float | None = None, stop_time: float | None = None, step: float = 1e-3,
              algorithm: str = "iqn-ils", flywheel_inertia: float | None = None, steps=DEFAULT_STEPS,
              error_window: float = 0.04, references=("physical",), iterative=("iqn-ils",),
              stability_flywheels=(), master=CouplingMaster, long_study: bool = False, study_steps=STUDY_STEPS,
              study_stop_time: float = 3.3, study_cache=None, crank_motion: str | None = None,
              substeps: int | None = None) -> Result:
    """Run-up, coupling study and flywheel stability into out_dir (options: ``cosim --help``).

    flywheel_inertia None: the FMU's for an iterative algorithm, EXPLICIT_COUPLING_FLYWHEEL_INERTIA
    for an explicit one; iterative: the methods of the coupling study without flywheel; long_study:
    also step_study to study_stop_time [s] at study_steps [s], its runs kept in study_cache. crank_motion
    ("linear", "hermite" or "quintic", harness.motor_linkage.crank_motion_coupling) and substeps (the
    linkage's internal steps per communication step, its internal_step = step / substeps) set the run-up's
    crank speed within a step; by default (None) an iterative run-up hands the cubic ("hermite") in
    DEFAULT_SUBSTEPS substeps (so does "quintic"), an explicit one the linear speed at the linkage's own internal_step (docs/fmi.md, The crank
    motion within a step: the cubic needs the substeps, at the linkage's own step it is no better and at
    0.5 ms unstable).
    """
    out_dir, t_all = start(out_dir)
    motor = motor_parameters(fmu_dir)
    v = float(voltage) if voltage is not None else float(motor["voltage"])
    if stop_time is None:
        stop_time = 0.35 if quick else 0.6
    if algorithm not in METHODS + ALGORITHMS:
        raise ValueError(f"algorithm must be one of {METHODS + ALGORITHMS}, got {algorithm!r}")
    if crank_motion is None:
        crank_motion = "hermite" if algorithm in METHODS else "linear"
    if substeps is None and crank_motion in ("hermite", "quintic"):
        substeps = DEFAULT_SUBSTEPS
    if crank_motion != "linear" and algorithm not in METHODS:
        raise ValueError(f"crank_motion {crank_motion!r} needs an iterative algorithm ({', '.join(METHODS)}), "
                         f"got {algorithm!r}")
    if substeps is not None and not (isinstance(substeps, int) and substeps >= 1):
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if flywheel_inertia is None:
        flywheel_inertia = (float(motor["flywheel_inertia"]) if algorithm in METHODS
                            else EXPLICIT_COUPLING_FLYWHEEL_INERTIA)
    motor = {**motor, "flywheel_inertia": float(flywheel_inertia)}
    fly = {"motor.flywheel_inertia": float(flywheel_inertia)}
    stability_flywheels = tuple(stability_flywheels or ())
    files = []
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda msg: None)

    # (a) run-up ------------------------------------------------------------
    say(f"cosim: run-up from rest at {v:g} V, {algorithm}, h = {step:g} s, flywheel {flywheel_inertia:g} kg.m2, "
        f"crank speed {crank_motion}" + (f" in {substeps} linkage substeps" if substeps else "") + f", to {stop_time:g} s")
    t1 = _time.perf_counter()
    within = {"linkage.internal_step": step / substeps} if substeps else {}
    coupling = crank_motion_coupling(crank_motion) if algorithm in METHODS else None
    runup, runup_coupling = cosimulate(fmu_dir, step, stop_time, algorithm, voltage=v, parameters={**fly, **within},
                                       progress=Progress("run-up", progress), master=master, summary=True,
                                       coupling=coupling)
    runup_seconds = _time.perf_counter() - t1
    files.append(write_csv(out_dir / "cosim_runup.csv", runup))
    steady = steady_state(runup, motor, v)
    steady.update(inertia_margin(motor))
    say(f"cosim: steady mean speed {steady['mean_speed_rpm']:.3f} rpm, ripple {steady['ripple_pp_rpm']:.3f} rpm")

    const_time = 0.6  # two revolutions at 200 rpm: periodic after about one
    t1 = _time.perf_counter()
    const = constant_speed_run(fmu_dir, steady["mean_speed_rad_s"], const_time, step,
                               progress=Progress("constant speed", progress))
    const_seconds = _time.perf_counter() - t1
    files.append(write_csv(out_dir / "cosim_constant_speed.csv", const))
    names = ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")
    by_angle_cs = strains_by_angle(runup, names)
    by_angle_c = strains_by_angle(const, names)
    strain_cmp = {}
    for n in names:
        a, b = by_angle_cs[n], by_angle_c[n]
        strain_cmp[n] = {"pp_cosim": float(a.max() - a.min()), "pp_constant_speed": float(b.max() - b.min()),
                         "max_abs_diff": float(np.max(np.abs(a - b))),
                         "max_diff_vs_pp": float(np.max(np.abs(a - b)) / (b.max() - b.min()))}
    angle_table = structured({"crank_angle_deg": by_angle_cs["angle_deg"],
                              **{f"cosim_{n}": by_angle_cs[n] for n in names},
                              **{f"constant_speed_{n}": by_angle_c[n] for n in names}}, first="crank_angle_deg")
    files.append(write_csv(out_dir / "cosim_last_revolution_by_angle.csv", angle_table))
    files += plots.cosim_runup_figures(out_dir, runup, steady, by_angle_cs, by_angle_c, show_plot)
    files += iterations_figure(out_dir, runup, runup_coupling.get("iterations"), algorithm, show_plot)

    # (b) coupling error ------------------------------------------------------
    say(f"cosim: coupling study over {error_window:g} s, steps {', '.join(f'{s:g}' for s in steps)} s; "
        "monolithic references (solve_ivp Radau) first")
    ref_kw = {"ref_rtol": 1e-6, "ref_atol_scale": 100.0, "check_rtol": 1e-5, "check_atol_scale": 1000.0}
    study = coupling_study(fmu_dir, steps, ALGORITHMS, error_window, voltage=v, progress=False,
                           references=references, master=master,
                           parameters={"motor.flywheel_inertia": EXPLICIT_COUPLING_FLYWHEEL_INERTIA}, **ref_kw)
    if iterative:
        it_study = coupling_study(fmu_dir, steps, tuple(iterative), error_window, voltage=v, progress=False,
                                  references=("physical",), master=master,
                                  parameters={"motor.flywheel_inertia": 0.0}, **ref_kw)
        study = merge_studies(study, it_study, "no_flywheel")
    files.append(write_csv(out_dir / "cosim_coupling_error.csv", rows_table(study["rows"], "algorithm")))
    for name, ref in study["references"].items():
        files.append(write_csv(out_dir / f"cosim_monolithic_{name}.csv", ref))
    files += coupling_error_figure(out_dir, study, show_plot)
    for row in study["rows"]:
        say(f"  {row['algorithm']:12s} J_f = {row['flywheel_inertia']:g} h = {row['step']:.0e} s: "
            + ", ".join(f"{name}: speed rms {row[f'{name}.speed_rms']:.2e} rad/s, strain rms "
                        f"{row[f'{name}.strain_rms']:.2e}" for name in study["row_reference"][row["algorithm"]])
            + f", drift {row['drift_end']:.2e} rad")

    # (c) stability against the flywheel ---------------------------------------
    stability = []
    if stability_flywheels:
        say("cosim: stability of the explicit coupling, flywheel_inertia "
            f"{', '.join(f'{f:g}' for f in stability_flywheels)} kg.m2, run-ups of 1 s")
        stability = flywheel_stability(fmu_dir, stability_flywheels, steps, ALGORITHMS, 1.0, voltage=v,
                                       progress=progress, master=master)
        table = rows_table(stability, "flywheel_inertia", ("flywheel_inertia", "algorithm", "step",
                           "drive_over_max_rigid_inertia", "stable", "failed_at", "max_torque_Nm", "oscillation_Nm",
                           "ripple_percent", "component", "message", "seconds"), text=("message", "component"))
        files.append(write_csv(out_dir / "cosim_flywheel_stability.csv", table))
        for row in stability:
            say(f"  J_f = {row['flywheel_inertia']:g} kg.m2 {row['algorithm']:12s} h = {row['step']:.0e} s: "
                + ("stable" if row["stable"] else "UNSTABLE")
                + (f", failed at t = {row['failed_at']:.4f} s" if "failed_at" in row else
                   f", torque oscillation {row['oscillation_Nm']:.2e} N.m"))

    step_numbers = None
    if long_study:
        say(f"cosim: step study, steps {', '.join(f'{h:g}' for h in study_steps)} s, to {study_stop_time:g} s, "
            "against the monolithic reference (long: see harness.cosim_studies.step_study)")
        full = step_study(out_dir, fmu_dir, study_steps, study_stop_time, voltage=v, show_plot=show_plot,
                          progress=progress, cache=study_cache)
        files += [Path(f) for f in full.get("files", [])]
        step_numbers = {k: full[k] for k in ("steps", "stop_time", "runup_window", "steady_from", "explicit_flywheel",
                                             "internal_step", "rows", "orders", "interface_floor", "reference_seconds")}

    result = {
        "step_study": step_numbers, "voltage": v, "stop_time": stop_time, "step": step, "algorithm": algorithm,
        "crank_motion": crank_motion, "substeps": substeps,
        "flywheel_inertia": float(flywheel_inertia), "runup_coupling": runup_coupling, "steady": steady,
        "strains_vs_constant_speed": strain_cmp,
        "drift_runup_end_rad": float(runup["motor.angle"][-1] - runup["linkage.crank_angle"][-1]),
        "coupling": {"window": error_window, "steps": list(study["steps"]), "references": list(references),
                     **{k: study[k] for k in ("row_reference", "rows", "orders", "reference_info", "reference_check")}},
        "stability": stability,
        "seconds": {"runup": runup_seconds, "constant_speed": const_seconds,
                    "references": {k: v["seconds"] for k, v in study["reference_info"].items()},
                    "coupling_runs": float(sum(r["seconds"] for r in study["rows"])),
                    "stability_runs": float(sum(r["seconds"] for r in stability)),
                    "total": _time.perf_counter() - t_all},
        "files": files,
    }
    result["summary"] = _summary(result)
    return Result(_section(result, files), result, files, _time.perf_counter() - t_all)


def _summary(r: dict) -> str:
    s = r["steady"]
    within = (f", crank speed {r['crank_motion']}" + (f" in {r['substeps']} linkage substeps" if r.get("substeps")
                                                      else ""))
    lines = [f"Run-up at {r['voltage']:g} V ({r['algorithm']}, h = {r['step']:g} s{within}): mean speed over the last "
             f"revolution {s['mean_speed_rpm']:.3f} rpm (motor equations with the mean load "
             f"{s['mean_load_torque_Nm']:.4f} N.m: {s['expected_mean_speed_rpm']:.3f} rpm; no load "
             f"{s['no_load_speed_rpm']:.3f} rpm), ripple {s['ripple_pp_rpm']:.3f} rpm peak-to-peak "
             f"({s['ripple_percent']:.2f} %)."]
    rc = r.get("runup_coupling") or {}
    if rc:
        lines.append(f"Motor as run: flywheel_inertia = {r['flywheel_inertia']:g} kg.m²; {r['algorithm']} took "
                     f"{rc['iterations_mean']:.2f} evaluations per macro step on average (max "
                     f"{rc['iterations_max']}), {rc['unconverged_steps']} step(s) accepted unconverged.")
    c = r["coupling"]
    for alg, o in c["orders"].items():
        fly = next(row["flywheel_inertia"] for row in c["rows"] if row["algorithm"] == alg)
        parts = [f"{name}: {o[f'{name}.strain_rms']:.2f} (coupler strain), {o[f'{name}.speed_rms']:.2f} (speed), "
                 f"{o[f'{name}.torque_rms']:.2f} (torque)" for name in c["row_reference"][alg]]
        lines.append(f"{alg} (J_f = {fly:g} kg.m²): observed orders against " + "; against ".join(parts) + ".")
    if "physical" in c["references"]:
        finest = [row for row in c["rows"] if row["step"] == min(c["steps"]) and row["algorithm"] in ALGORITHMS]
        worst = max(row["physical.strain_rms"] for row in finest)
        lines.append(
            "In the explicit schemes the ElasticLinkage FMU extrapolates crank_speed over each step with the "
            "crank acceleration estimated from its input history, so the inertia loads of the crank's "
            "acceleration enter the co-simulated linkage and the error against the physical reference shrinks "
            f"with the step (coupler strain RMS {worst:.2%} of the reference at h = {min(c['steps']):g} s); "
            "the estimate reaches the motor one step late, and only the flywheel "
            f"(J_f = {EXPLICIT_COUPLING_FLYWHEEL_INERTIA:g} kg.m²) keeps that loop stable. The iterated "
            "step hands the linkage the converged crank speed, linear over the step or (crank speed hermite, "
            "the run-up's default) the cubic through speed and acceleration at both points, the acceleration "
            "at the step's end the motor's under the linkage's instantaneous torque there, and the motor the "
            "linkage's step-mean torque, with the motor as specified.")
    lines.append(
        f"Drive inertia at the crank in the run-up J n² + J_f = {s['drive_inertia_at_crank_kgm2']:.4g} kg.m², "
        f"{s['drive_over_max_rigid_inertia']:.2f} × the linkage's largest rigid inertia "
        f"(I(θ) = {s['rigid_inertia_min_kgm2']:.1e} … {s['rigid_inertia_max_kgm2']:.1e} kg.m²).")
    stab = r.get("stability") or []
    for fly in sorted({row["flywheel_inertia"] for row in stab}):
        sel = [row for row in stab if row["flywheel_inertia"] == fly]
        bad = [f"{row['algorithm']} {row['step']:g} s" + (f" (failed at {row['failed_at']:.3f} s)"
                                                          if "failed_at" in row else " (burst)")
               for row in sel if not row["stable"]]
        lines.append(f"flywheel_inertia = {fly:g} kg.m² ({sel[0]['drive_over_max_rigid_inertia']:.1f} × max I): "
                     + (f"unstable in {len(bad)} of {len(sel)} runs: " + ", ".join(bad) if bad
                        else f"stable in all {len(sel)} runs") + ".")
    return "\n".join(lines)


def _section(r: dict, files) -> Section:
    s, c = r["steady"], r["coupling"]
    sec = Section("Motor–linkage co-simulation (DcMotor + ElasticLinkage FMUs)")
    for line in r["summary"].split("\n"):
        sec.text(line)
    sec.table(["quantity", "value"],
              [["mean speed, last revolution [rpm]", f"{s['mean_speed_rpm']:.3f}"],
               ["expected from the motor equations [rpm]", f"{s['expected_mean_speed_rpm']:.3f}"],
               ["speed ripple peak-to-peak [rpm]", f"{s['ripple_pp_rpm']:.3f} ({s['ripple_percent']:.2f} %)"],
               ["mean current [A]", f"{s['mean_current_A']:.4f}"],
               ["mean load torque [N.m]", f"{s['mean_load_torque_Nm']:.4f}"],
               ["crank torque min / max [N.m]", f"{s['torque_min_Nm']:.4f} / {s['torque_max_Nm']:.4f}"],
               ["drift motor.angle − linkage.crank_angle at the end [rad]", f"{r['drift_runup_end_rad']:.3e}"]]
              + [[f"{n}: peak-to-peak co-simulation / constant speed, max difference / p2p",
                  f"{d['pp_cosim']:.5g} / {d['pp_constant_speed']:.5g}, {d['max_diff_vs_pp']:.2e}"]
                 for n, d in r["strains_vs_constant_speed"].items()],
              f"Run-up at {r['voltage']:g} V, {r['algorithm']}, h = {r['step']:g} s, {r['stop_time']:g} s")
    refs = c["references"]

    def cells(row, metric):
        return [f"{row[f'{n}.{metric}']:.3e}" if f"{n}.{metric}" in row else "" for n in refs]

    sec.table(["scheme", "J_f [kg.m²]", "step [s]"] + [f"{n}: speed RMS [rad/s]" for n in refs]
              + [f"{n}: torque RMS [1]" for n in refs] + [f"{n}: coupler strain RMS [1]" for n in refs]
              + ["drift at the end [rad]"],
              [[row["algorithm"], f"{row['flywheel_inertia']:g}", f"{row['step']:g}"] + cells(row, "speed_rms")
               + cells(row, "torque_rms") + cells(row, "strain_rms") + [f"{row['drift_end']:.3e}"]
               for row in c["rows"]],
              f"Coupling error against the monolithic reference (of the same motor) over the first "
              f"{c['window']:g} s")
    it = r.get("step_study")
    if it:
        rows = [row for row in it["rows"] if row.get("stable") and "runup.torque_rms" in row]
        sec.table(["scheme", "J_f [kg.m²]", "step [s]", "evaluations mean / max", "wall as run [s]",
                   "run-up: speed RMS / max [rad/s]", "run-up: torque RMS [1]", "run-up: coupler strain RMS [1]",
                   "steady: torque RMS [1]", "steady: coupler / rocker strain RMS [1]", "crank work error [1]"],
                  [[row["scheme"], f"{row['flywheel_inertia']:g}", f"{row['step']:g}",
                    f"{row['iterations_mean']:.2f} / {row['iterations_max']}", f"{row['seconds']:.1f}",
                    f"{row['runup.speed_rms']:.2e} / {row['runup.speed_max']:.2e}", f"{row['runup.torque_rms']:.2e}",
                    f"{row['runup.coupler_strain_rms']:.2e}",
                    f"{row['steady.torque_rms']:.2e}" if "steady.torque_rms" in row else "",
                    (f"{row['steady.coupler_strain_rms']:.2e} / {row['steady.rocker_strain_rms']:.2e}"
                     if "steady.torque_rms" in row else ""), f"{row['work_rel_error']:+.2e}"] for row in rows]
                  + [[row["scheme"], f"{row['flywheel_inertia']:g}", f"{row['step']:g}",
                      f"refused / failed at t = {row.get('failed_at')} s", "", "", "", "", "", "", ""]
                     for row in it["rows"] if not row.get("stable")],
                  f"Step study against the monolithic reference of the same motor (run-up window "
                  f"[0, {it['runup_window']:g}] s, steady window [{it['steady_from']:g}, {it['stop_time']:g}] s; "
                  f"linkage internal_step {it['internal_step'] or 'the FMU default'})")
        sec.table(["step [s]", "run-up: torque [1]", "run-up: speed [rad/s]", "steady: torque [1]",
                   "steady: speed [rad/s]"],
                  [[f"{f['step']:g}", f"{f['runup.torque_rms']:.2e}", f"{f['runup.speed_rms']:.2e}",
                    f"{f['steady.torque_rms']:.2e}", f"{f['steady.speed_rms']:.2e}"] for f in it["interface_floor"]],
                  "What an exchange linear over each step can carry at all: the reference's torque and speed "
                  "sampled every h, linear in between, RMS against themselves (harness.cosim_studies.interface_floor)")
    if r["stability"]:
        sec.table(["flywheel [kg.m²]", "ordering", "step [s]", "stable", "detail"],
                  [[f"{row['flywheel_inertia']:g}", row["algorithm"], f"{row['step']:g}", str(row["stable"]),
                    f"failed at {row['failed_at']:.4f} s" if "failed_at" in row
                    else f"torque oscillation {row['oscillation_Nm']:.2e} N.m"] for row in r["stability"]],
                  "Stability of the explicit coupling against the crank-shaft flywheel")
    for f in files:
        if str(f).endswith(".png"):
            sec.figure(f, Path(f).stem.replace("_", " "))
    return sec
