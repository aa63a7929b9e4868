"""Benchmark of the models and FMUs: one table of medians over repeats, ratios from the same run.

    python -m harness bench [--out DIR] [--repeat 3] [--quick] [--sections 1 4]   (default DIR: results/bench)

Each row: wall time median [min..max] over the repeats, real-time factor, and the error against a
refined solution (each section's heading says which). Sections: 1. the linkage scenario (quintic
crank-speed ramp to 200 rpm over 0.6 s, then 10 revolutions) stepped as model, reduced model, FMU
(FMU2Slave loop, fmpy.simulate_fmu), scipy's Radau and Exudyn (``[bench]``, harness.bench_exudyn);
2. the cantilever release test (1.6 N, parabolic damping, 1 s); 3. the Padé exponential against
scipy.linalg.expm on the models' step matrices; 4. cost against elements per link (bench_elements.png).
Not a test: figures depend on the machine; the ratios are what carries over.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg
from scipy.integrate import solve_ivp
from scipy.signal import find_peaks

from linkdamp.cantilever import CantileverModel, CantileverParameters, ReducedCantilever
from linkdamp.fourbar import FourBarModel, FourBarParameters
from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE, DEFAULT_CONDENSATION, ReducedFourBarModel, ReducedIntegrator
from linkdamp.integrator import ExponentialIntegrator, first_order
from linkdamp.kinematics import CrankMotion
from linkdamp.pade import expm_pade

RPM = 2.0 * math.pi / 60.0
RAMP_TIME = 0.6                     # [s]
TOP_SPEED = 200.0 * RPM             # [rad/s]
SCENARIO_END = RAMP_TIME + 10 * 2.0 * math.pi / TOP_SPEED   # 3.6 s
RELEASE_FORCE, RELEASE_END = 1.6, 1.0


# ------------------------------------------------------------------ scenario
def ramp_speed(t: float) -> float:
    """Quintic ramp 0 -> 200 rpm over RAMP_TIME, then constant [rad/s]."""
    s = min(max(t / RAMP_TIME, 0.0), 1.0)
    return TOP_SPEED * s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def ramp_state(t: float) -> tuple[float, float, float]:
    """(theta, omega, alpha) of the ramp at t [s], exact."""
    if t >= RAMP_TIME:
        return TOP_SPEED * (0.5 * RAMP_TIME + (t - RAMP_TIME)), TOP_SPEED, 0.0
    s = t / RAMP_TIME
    theta = TOP_SPEED * RAMP_TIME * s**4 * (2.5 - 3.0 * s + s * s)
    alpha = TOP_SPEED / RAMP_TIME * 30.0 * s * s * (1.0 - s) ** 2
    return theta, ramp_speed(t), alpha


def peaks_after_ramp(time_, coupler, rocker) -> np.ndarray:
    after = np.asarray(time_) >= RAMP_TIME
    return np.array([np.abs(np.asarray(coupler)[after]).max(), np.abs(np.asarray(rocker)[after]).max()])


def linkage_model_run(dt: float, iteration: str, elements: int = 4, reduced: int = 0,
                      kernel: bool | None = None, condense_above=None, reuse: float = 0.0) -> np.ndarray:
    """The scenario stepped like the FMU (crank speed sampled per step, its slope extrapolated), the
    model built in the run: the full model (reduced = 0) or ReducedFourBarModel on `reduced` Ritz vectors
    (kernel None: the compiled step when available, False: the Python step; condense_above None: no
    static condensation; reuse: ReducedIntegrator's exponential_reuse, the exponential kept after each
    step as ElasticLinkage keeps it)."""
    params = FourBarParameters(elements_per_link=elements)
    if reduced:
        model = ReducedFourBarModel(params, reduced, kernel=kernel, condense_above=condense_above)
        integ = ReducedIntegrator(model, iteration=iteration, exponential_reuse=reuse)
    else:
        model = FourBarModel(params)
        integ = ExponentialIntegrator(model, iteration=iteration)
    n = int(round(SCENARIO_END / dt))
    theta, prev = 0.0, None
    motion = CrankMotion(0.0, 0.0, 0.0, 0.0)
    z = model.quasi_static_state(0.0, motion)
    t_out, c_out, r_out = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        t = k * dt
        w = ramp_speed(t)
        alpha = 0.0 if prev is None else (w - prev) / dt
        motion = CrankMotion(t, theta, w, alpha)
        step = integ.step(z, t, dt, motion)
        if not step.converged:
            raise RuntimeError(step.message)
        z = step.z
        if reuse:
            integ.keep_exponential()
        out = model.outputs(t + dt, z, motion)
        t_out[k], c_out[k], r_out[k] = t + dt, out["coupler_mid_strain"], out["rocker_mid_strain"]
        theta += w * dt + 0.5 * alpha * dt * dt
        prev = w
    return peaks_after_ramp(t_out, c_out, r_out)


def linkage_radau(rtol: float) -> np.ndarray:
    """scipy Radau on the same equations, the crank motion exact."""
    model = FourBarModel()

    def motion(t):
        return CrankMotion(t, *ramp_state(t))

    z0 = model.quasi_static_state(0.0, motion(0.0))
    times = np.arange(1, int(round(SCENARIO_END / 1e-3)) + 1) * 1e-3
    sol = solve_ivp(lambda t, z: model.rhs(t, z, motion(t)), (0.0, SCENARIO_END), z0, method="Radau",
                    rtol=rtol, atol=rtol * 1e-6, t_eval=times, jac=lambda t, z: model.jacobian(t, z, motion(t)))
    if not sol.success:
        raise RuntimeError(sol.message)
    outs = [model.outputs(t, z, motion(t)) for t, z in zip(sol.t, sol.y.T)]
    return peaks_after_ramp(sol.t, [o["coupler_mid_strain"] for o in outs], [o["rocker_mid_strain"] for o in outs])


def _fmu_loop(fmu, step, names, **params):
    """The scenario through the harness's FMU2Slave driver, crank_speed set every step: the outputs
    `names` at every step, shape (n, len(names)), and the loop's wall and CPU time per doStep [s]."""
    from .fmi import Instance

    n = int(round(SCENARIO_END / step))
    out = np.empty((n, len(names)))
    with Instance(fmu, "bench") as inst:
        inst.initialize(0.0, SCENARIO_END, crank_speed=0.0, **params)
        write, read = inst.real_writer(["crank_speed"]), inst.real_reader(names)
        start, cpu = time.perf_counter(), time.process_time()
        for k in range(n):
            write([ramp_speed(k * step)])
            inst.step(k * step, step)
            out[k] = read()
        return out, (time.perf_counter() - start) / n, (time.process_time() - cpu) / n


def linkage_fmu(fmu, step: float = 1e-3, **params) -> np.ndarray:
    """ElasticLinkage through the harness's FMU2Slave driver: peaks_after_ramp."""
    out = _fmu_loop(fmu, step, ["coupler_mid_strain", "rocker_mid_strain"], **params)[0]
    return peaks_after_ramp(step * np.arange(len(out)) + step, out[:, 0], out[:, 1])


def linkage_fmu_ab(old_fmu, new_fmu, repeat: int = 5, step: float = 1e-3, **params) -> float:
    """Two builds of ElasticLinkage alternately (old, new, old, ...) in the loop of linkage_fmu, every
    output read at every step: prints each pair's wall and CPU time per doStep (the loop only),
    whether the outputs are equal and their largest difference relative to each output's largest
    magnitude; returns the median of the wall-time ratios new / old."""
    from linkdamp.fourbar.outputs import OUTPUT_NAMES

    names = list(OUTPUT_NAMES) + ["crank_torque_mean"]
    ratios, cpu_ratios = [], []
    for r in range(repeat):
        (out_a, a, ca), (out_b, b, cb) = (_fmu_loop(fmu, step, names, **params) for fmu in (old_fmu, new_fmu))
        ratios.append(b / a)
        cpu_ratios.append(cb / ca)
        rel = float(np.max(np.max(np.abs(out_b - out_a), axis=0) / np.maximum(np.max(np.abs(out_a), axis=0), 1e-300)))
        print(f"pair {r + 1}: old {a * 1e6:.0f} us/doStep, new {b * 1e6:.0f} us/doStep, new/old {b / a:.3f} "
              f"(CPU time: old {ca * 1e6:.0f}, new {cb * 1e6:.0f} us, new/old {cb / ca:.3f}), "
              f"outputs equal: {np.array_equal(out_a, out_b)} (largest difference {rel:.1e} of the output's "
              f"largest magnitude)", flush=True)
    ratio = statistics.median(ratios)
    print(f"median new/old {ratio:.3f} [{min(ratios):.3f}..{max(ratios):.3f}] over {repeat} pairs; CPU time "
          f"{statistics.median(cpu_ratios):.3f} [{min(cpu_ratios):.3f}..{max(cpu_ratios):.3f}]")
    return ratio


def linkage_simulate_fmu(fmu, step: float = 1e-3, record=None, **params) -> np.ndarray:
    """ElasticLinkage through fmpy.simulate_fmu with the ramp as an input table (fmpy interpolates it
    and records the outputs at every communication point): the two mid strains, or with `record` the
    names given besides them ("all": every output, crank_torque_mean included)."""
    import fmpy
    from linkdamp.fourbar.outputs import OUTPUT_NAMES

    names = ["coupler_mid_strain", "rocker_mid_strain"]
    if record is not None:
        extra = list(OUTPUT_NAMES) + ["crank_torque_mean"] if record == "all" else list(record)
        names += [name for name in extra if name not in names]

    times = np.arange(int(round(SCENARIO_END / step)) + 1) * step
    table = np.array(list(zip(times, [ramp_speed(t) for t in times])),
                     dtype=[("time", float), ("crank_speed", float)])
    res = fmpy.simulate_fmu(str(fmu), stop_time=SCENARIO_END, output_interval=step, step_size=step,
                            input=table, start_values={"crank_speed": 0.0, **params},
                            output=names)
    return peaks_after_ramp(res["time"], res["coupler_mid_strain"], res["rocker_mid_strain"])


# ---------------------------------------------------------------- cantilever
def envelope(time_, strain) -> tuple[np.ndarray, np.ndarray]:
    """Peaks of |strain| with 3-point parabolic interpolation: (times, values)."""
    a = np.abs(np.asarray(strain))
    idx, _ = find_peaks(a)
    idx = idx[(idx > 0) & (idx < a.size - 1)]
    y0, y1, y2 = a[idx - 1], a[idx], a[idx + 1]
    den = y0 - 2.0 * y1 + y2
    off = np.where(den != 0.0, 0.5 * (y0 - y2) / np.where(den != 0.0, den, 1.0), 0.0)
    h = time_[1] - time_[0]
    return time_[idx] + off * h, y1 - 0.25 * (y0 - y2) * off


def envelope_error(run, ref) -> float:
    """Largest |envelope / reference envelope - 1| over the reference's peaks in the run's span."""
    tr, vr = ref
    t, v = run
    inside = (tr >= t[0]) & (tr <= t[-1])
    return float(np.max(np.abs(np.interp(tr[inside], t, v) / vr[inside] - 1.0)))


def cantilever_model_run(dt: float, iteration: str, ritz_vectors: int = 0) -> dict:
    """The release test with the model (ritz_vectors 0: the full model, else ReducedCantilever): "modal"
    (times, first-mode amplitude sqrt(q1^2 + (q1'/w1)^2) at every step) and "strain" (times, root strain)."""
    model = CantileverModel(CantileverParameters(damping_model=1))
    run = model if not ritz_vectors else ReducedCantilever(model, ritz_vectors)
    out = run.simulate(RELEASE_END, dt, initial_tip_force=RELEASE_FORCE, iteration=iteration, return_states=True)
    z = out["z"] if not ritz_vectors else np.array([run.full_state(x) for x in out["z"]])
    lam, vec = scipy.linalg.eigh(model.K, model.M, subset_by_index=[0, 0])
    mphi, n = model.M @ vec[:, 0], model.n_dof
    amp = np.hypot(z[:, :n] @ mphi, z[:, n:] @ mphi / math.sqrt(lam[0]))
    return {"modal": (out["time"], amp), "strain": (out["time"], out["root_strain"])}


def modal_error(run, ref) -> float:
    """Largest |first-mode amplitude / reference's - 1| over the run's steps."""
    t, a = run["modal"]
    tr, ar = ref["modal"]
    return float(np.max(np.abs(a / np.interp(t, tr, ar) - 1.0)))


def sampled_envelope(ref, step: float):
    """Envelope of the reference's root strain sampled every `step` [s], as the FMU rows' is taken."""
    t, y = ref["strain"]
    every = int(round(step / (t[1] - t[0])))
    return envelope(t[::every], y[::every])


def cantilever_fmu(fmu, step: float | None = None, **params):
    """DampedCantilever in an FMU2Slave loop at `step` (None: its default experiment's): the envelope
    of root_strain, the wall time per doStep [s] and the step."""
    from fmpy import read_model_description

    from .fmi import Instance

    if step is None:
        step = float(read_model_description(str(fmu)).defaultExperiment.stepSize)
    n = int(round(RELEASE_END / step))
    t_out, e_out = np.empty(n + 1), np.empty(n + 1)
    with Instance(fmu, "bench") as inst:
        inst.initialize(0.0, RELEASE_END, initial_tip_force=RELEASE_FORCE, tip_force=0.0, damping_model=1,
                        **params)
        read = inst.real_reader(["root_strain"])
        t_out[0], e_out[0] = 0.0, read()[0]
        t0 = time.perf_counter()
        for k in range(n):
            inst.step(k * step, step)
            t_out[k + 1], e_out[k + 1] = (k + 1) * step, read()[0]
        per_step = (time.perf_counter() - t0) / n
    return envelope(t_out, e_out), per_step, step


# ------------------------------------------------------------------- timing
def timed(fn, repeat: int):
    """(result of the last call, median, min, max wall time [s]) over `repeat` calls."""
    walls, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t0)
    return result, statistics.median(walls), min(walls), max(walls)


def timed_in_turn(fns, repeat: int, clock=time.perf_counter, calls: int = 1):
    """Each of `fns` called `calls` times per round, `repeat` rounds after one untimed call each: [(result
    of the last call, median, min, max time per call [s])] per function and the times by round (rows) and
    function (columns), by `clock` (wall time; time.process_time: CPU time). A machine whose speed drifts
    over minutes slows every function of a round alike, so ratios taken within rounds hold; the untimed
    call takes the first calls' extraction, loading, caches and the machine's own warm-up (the first
    rounds run up to 2.5x slower on a shared virtual machine)."""
    walls = np.empty((repeat, len(fns)))
    results = [fn() for fn in fns]
    for i in range(repeat):
        for j, fn in enumerate(fns):
            t0 = clock()
            for _ in range(calls):
                results[j] = fn()
            walls[i, j] = (clock() - t0) / calls
    return [(results[j], float(np.median(walls[:, j])), float(walls[:, j].min()), float(walls[:, j].max()))
            for j in range(len(fns))], walls


def _row(label, settings, sim_time, timing, error_text):
    _, med, lo, hi = timing
    return (f"| {label} | {settings} | {med:.3g} s [{lo:.3g}..{hi:.3g}] | {sim_time / med:.3g}x | "
            f"{error_text} |")


def header() -> list[str]:
    import fmpy

    try:
        import exudyn
        exu = exudyn.__version__
    except ImportError:
        exu = "not installed"
    cpu = platform.processor() or platform.machine()
    return [f"machine: {platform.platform()}, {cpu}, {os.cpu_count()} logical CPUs; "
            f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"fmpy {fmpy.__version__}, exudyn {exu}; BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}"]


#: Exudyn settings (elements per link, dt [s]), cheapest first: the row is the first within 1 % of EXUDYN_REFINED.
EXUDYN_CANDIDATES = ((6, 5e-3), (8, 5e-3), (8, 4e-3), (10, 4e-3), (10, 2e-3), (12, 2e-3), (16, 1e-3))
EXUDYN_REFINED = (20, 2.5e-4)


#: The ElasticLinkage FMU's modes in the speed rows (label, parameters).
FMU_MODES = (("defaults", {}), ("condensation_frequency 0 (none)", {"condensation_frequency": 0.0}),
             ("condensation_frequency 400 Hz", {"condensation_frequency": 400.0}))


def exudyn_run(elements: int, dt: float) -> np.ndarray:
    """The scenario in Exudyn (harness.bench_exudyn): peaks_after_ramp."""
    from . import bench_exudyn
    return bench_exudyn.linkage_exudyn(ramp_state, SCENARIO_END, dt, elements, after=RAMP_TIME)


def exudyn_settings(elements: int, dt: float) -> str:
    return f"ANCF {elements} el./link, dt {dt * 1e3:g} ms, generalized-alpha, sparse"


COARSE_STEPS = (4e-3, 5e-3, 6e-3, 8e-3, 10e-3, 12e-3)  # [s], tried finest first
COARSE_CONDENSATION = 400.0  # [Hz]: no dynamic direction near these steps' frequencies


def coarsest_condensed_step(ref: np.ndarray, quick: bool) -> tuple[float, str]:
    """The coarsest of COARSE_STEPS up to which the reduced model condensed above COARSE_CONDENSATION keeps
    the scenario's peak mid strains within 1 % of `ref` (the full model refined) at every step tried:
    (step [ms], a note with each step tried and its errors). The exponential step is exact for the
    homogeneous part, so with the directions above 400 Hz condensed the step is bounded by the load's
    harmonics and the crank speed's sampling, not by the stiffest mode."""
    tried, best = [], 2e-3   # none within 1 %: the 2 ms of the rows above
    for dt in COARSE_STEPS[:3] if quick else COARSE_STEPS:
        peaks = linkage_model_run(dt, "forcing", reduced=DEFAULT_BASIS_SIZE, condense_above=COARSE_CONDENSATION)
        e = np.abs(peaks / ref - 1.0) * 100.0
        tried.append(f"{dt * 1e3:g} ms {e[0]:.2f} % / {e[1]:.2f} %")
        if not np.all(e <= 1.0):
            break
        best = dt
    return best * 1e3, (f"Coarsest step of the reduced model condensed above {COARSE_CONDENSATION:g} Hz with "
                        f"every finer step tried within 1 % (peak mid strains, coupler / rocker): "
                        f"{'; '.join(tried)}.")


def section_linkage(repeat: int, quick: bool, fmu_dir=None) -> list[str]:
    from . import bench_exudyn
    from .fmi import fmu_path

    ref_dt = 5e-4 if quick else 2.5e-4
    lines = ["", f"### 1. Linkage scenario ({SCENARIO_END:.1f} s simulated; error: peak |mid strain| "
             f"after the ramp, coupler / rocker, against the same model refined: ours at dt = "
             f"{ref_dt * 1e3:g} ms with the paper's iteration, Exudyn at {EXUDYN_REFINED[0]} el./link, "
             f"dt {EXUDYN_REFINED[1] * 1e3:g} ms)",
             "", "| run | settings | wall | real time | peak strain error |", "|---|---|---|---|---|"]
    ref = linkage_model_run(ref_dt, "exponential")
    notes = [f"Peak |mid strain| after the ramp, ours refined: coupler {ref[0]:.5g}, rocker {ref[1]:.5g}."]

    def err(peaks, against=ref):
        e = np.abs(peaks / against - 1.0) * 100.0
        return f"{e[0]:.2f} % / {e[1]:.2f} %"

    fmu = fmu_path("ElasticLinkage", fmu_dir)
    r = DEFAULT_BASIS_SIZE
    red = f"reduced model (r = {r} of 24)"
    cond = dict(reduced=r, condense_above=DEFAULT_CONDENSATION)
    model_rows = [("model", 1, "exponential", {}), ("model", 1, "forcing", {}), ("model", 2, "forcing", {}),
                  ("model", 2, "forcing", {"elements": 2}), (red, 1, "exponential", {"reduced": r}),
                  (red, 1, "forcing", {"reduced": r}), (red, 2, "forcing", {"reduced": r}),
                  *[(f"reduced model (r = {r} of 24, condensed above {DEFAULT_CONDENSATION:g} Hz)", ms, "forcing", cond)
                    for ms in (1, 2)],
                  *[(red + ", Python step", ms, "forcing", {"reduced": r, "kernel": False}) for ms in (1, 2)]]
    modes = FMU_MODES + (("reduced_basis_size 0 (full model)", {"reduced_basis_size": 0}),
                         ("iteration_scheme 0 (paper)", {"iteration_scheme": 0}))
    coarse = coarsest_condensed_step(ref, quick)
    notes.append(coarse[1])
    model_rows.append((f"reduced model (r = {r} of 24, condensed above {COARSE_CONDENSATION:g} Hz), coarsest step",
                       coarse[0], "forcing", dict(reduced=r, condense_above=COARSE_CONDENSATION)))
    runs, steps = [], {}   # steps: the model rows' integrator step [s] (the FMU rows': 1 ms)
    for label, ms, it, kw in model_rows:
        settings = f"{kw.get('elements', 4)} el./link, dt {ms:g} ms, {('fast', 'paper')[it == 'exponential']} iteration"
        runs.append((label, settings, lambda ms=ms, it=it, kw=kw: linkage_model_run(ms * 1e-3, it, **kw)))
        steps[(label, settings)] = ms * 1e-3
    runs += [("ElasticLinkage.fmu, FMU2Slave loop", f"{mode}, 1 ms", lambda p=p: linkage_fmu(fmu, **p))
             for mode, p in modes]
    runs += [("ElasticLinkage.fmu, fmpy.simulate_fmu", f"{mode}, 1 ms, input table",
              lambda p=p: linkage_simulate_fmu(fmu, **p)) for mode, p in modes[:4]]
    exudyn = bench_exudyn.available()
    if exudyn:   # its settings first (the cheapest within 1 % of its refined solution)
        exu_ref = exudyn_run(*EXUDYN_REFINED)
        notes.append(f"Exudyn refined ({EXUDYN_REFINED[0]} el./link, dt {EXUDYN_REFINED[1] * 1e3:g} ms): "
                     f"coupler {exu_ref[0]:.5g}, rocker {exu_ref[1]:.5g}, {err(exu_ref)} from ours refined "
                     f"(an independent flexible-multibody solution: ANCF cables, viscous damping).")
        candidates = EXUDYN_CANDIDATES[-2:] if quick else EXUDYN_CANDIDATES
        for el, dt in candidates:
            if np.all(np.abs(exudyn_run(el, dt) / exu_ref - 1.0) <= 0.01):
                break
        else:
            el, dt = candidates[-1]
        runs.append((f"Exudyn {bench_exudyn.version()}", exudyn_settings(el, dt), lambda: exudyn_run(el, dt)))
    timings, by_round = timed_in_turn([fn for _, _, fn in runs], repeat)   # drift and warm-up alike
    ours = runs[:-1] if exudyn else runs
    for (label, settings, _), timing in zip(ours, timings):
        lines.append(_row(label, settings, SCENARIO_END, timing, err(timing[0])))
    per_step = {(label, settings): timing[1] / round(SCENARIO_END / steps.get((label, settings), 1e-3)) * 1e6
                for (label, settings, _), timing in zip(ours, timings)}
    notes.append("Wall time per step (model rows: per integrator step with its outputs; FMU rows: per 1 ms "
                 "communication step, everything included): " + "; ".join(
                     f"{label} ({settings}): {us:.0f} µs" for (label, settings), us in per_step.items()) + ".")
    if not quick:
        for rtol in (1e-4, 1e-5, 1e-6):
            timing = timed(lambda: linkage_radau(rtol), 1)
            lines.append(_row("scipy solve_ivp Radau", f"rtol {rtol:g}, analytic Jacobian of Eq. (12)",
                              SCENARIO_END, timing, err(timing[0])))
            if np.all(np.abs(timing[0] / ref - 1.0) <= 0.01):
                break
    if not exudyn:
        lines.append("| Exudyn | — | not installed (pip install -e '.[bench]') | | |")
        return lines + [""] + notes
    lines.append(_row(runs[-1][0], runs[-1][1], SCENARIO_END, timings[-1], err(timings[-1][0], exu_ref)))
    j = next(i for i, (label, settings, _) in enumerate(runs)
             if label == "ElasticLinkage.fmu, fmpy.simulate_fmu" and settings.startswith("defaults"))
    ratios = by_round[:, j] / by_round[:, -1]
    notes.append(f"Exudyn's row: the cheapest of {', '.join(f'{e} el./{d * 1e3:g} ms' for e, d in candidates)} "
                 f"within 1 % of its refined solution. Every row but Radau's timed once per round, {repeat} "
                 f"rounds after an untimed one. ElasticLinkage.fmu through fmpy.simulate_fmu against Exudyn: "
                 f"{np.median(ratios):.3g} x Exudyn's wall time (median of the rounds' ratios, "
                 f"{ratios.min():.3g}..{ratios.max():.3g}).")
    return lines + [""] + notes


def section_cantilever(repeat: int, quick: bool, fmu_dir=None) -> list[str]:
    from linkdamp.cantilever import DEFAULT_RITZ_VECTORS as R

    from .fmi import fmu_path

    ref_dt = 1e-4 if quick else 2.5e-5
    lines = ["", f"### 2. Cantilever release ({RELEASE_FORCE} N, parabolic damping, {RELEASE_END} s; error "
             f"against the full model at dt = {ref_dt:g} s with the paper's iteration: for the model, the "
             f"first-mode modal amplitude at every step; for the FMU, the decay envelope of root_strain "
             f"at the communication points against the reference's sampled at the same points)", "",
             f"Each row timed once per round, {repeat} rounds after an untimed one: median [min..max].", "",
             "| run | settings | wall | real time | envelope error |", "|---|---|---|---|---|"]
    ref = cantilever_model_run(ref_dt, "exponential")
    fmu = fmu_path("DampedCantilever", fmu_dir)
    runs = [("model, full (30 DOFs)", "dt 1e-4 s, paper iteration", lambda: cantilever_model_run(1e-4, "exponential")),
            ("model, full (30 DOFs)", "dt 1 ms, fast iteration", lambda: cantilever_model_run(1e-3, "forcing")),
            ("model, reduced", f"{R} Ritz vectors, dt 2 ms, paper iteration",
             lambda: cantilever_model_run(2e-3, "exponential", R)),
            ("model, reduced", f"{R} Ritz vectors, dt 1 ms, reduced stepper",
             lambda: cantilever_model_run(1e-3, "reduced", R)),
            ("model, reduced", f"{R} Ritz vectors, dt 2 ms, reduced stepper (the FMU's default)",
             lambda: cantilever_model_run(2e-3, "reduced", R)),
            ("DampedCantilever.fmu, FMU2Slave loop", f"defaults ({R} Ritz vectors, internal_step 2 ms), 2 ms",
             lambda: cantilever_fmu(fmu)),
            ("DampedCantilever.fmu, FMU2Slave loop", "defaults, 1 ms", lambda: cantilever_fmu(fmu, 1e-3)),
            ("DampedCantilever.fmu, FMU2Slave loop", "ritz_vectors 0 (full model), internal_step 1 ms, 1 ms",
             lambda: cantilever_fmu(fmu, 1e-3, ritz_vectors=0, internal_step=1e-3)),
            ("DampedCantilever.fmu, FMU2Slave loop", "ritz_vectors 0, internal_step 1e-4 s, iteration_scheme 0 "
             "(paper), 0.5 ms", lambda: cantilever_fmu(fmu, 5e-4, ritz_vectors=0, internal_step=1e-4,
                                                      iteration_scheme=0))]
    notes = []
    runs = [run for run in runs if not (quick and "1e-4" in run[1])]
    timings, _ = timed_in_turn([fn for _, _, fn in runs], repeat)   # drift and warm-up alike for every row
    for (label, settings, _), timing in zip(runs, timings):
        res = timing[0]
        if isinstance(res, dict):
            e = modal_error(res, ref)
        else:
            (env, per_step, step) = res
            e = envelope_error(env, sampled_envelope(ref, step))
            notes.append(f"{label}, {settings}: the stepping loop {per_step * 1e6:.0f} µs per doStep, "
                         f"{step / per_step:.3g}x real time (last repeat; the row's wall includes "
                         "instantiation and initialization).")
        lines.append(_row(label, settings, RELEASE_END, timing, f"{100.0 * e:.2f} %"))
    step_us = _reduced_step_time(R)
    floor = _dc_motor_step_time(fmu_path("DcMotor", fmu_dir))
    notes.append(f"The reduced stepper alone ({R} Ritz vectors, dt 2 ms, no FMI): {step_us * 1e6:.0f} µs per "
                 f"step; the FMI floor, a DcMotor.fmu doStep (one cached exponential): {floor * 1e6:.0f} µs; "
                 "a DampedCantilever doStep is about their sum.")
    return lines + [""] + notes


def _dc_motor_step_time(fmu, n: int = 2000) -> float:
    """Mean wall time [s] of a DcMotor doStep at 1 ms in an FMU2Slave loop (the FMI floor)."""
    from .fmi import Instance

    with Instance(fmu, "floor") as inst:
        inst.initialize(0.0, n * 1e-3)
        t0 = time.perf_counter()
        for k in range(n):
            inst.step(k * 1e-3, 1e-3)
        return (time.perf_counter() - t0) / n


def _simulate_start_time(fmu, repeat: int = 5) -> tuple[float, float]:
    """(wall, CPU) time [s], medians of `repeat` runs after an untimed one, of fmpy.simulate_fmu of ElasticLinkage
    for one 1 ms step: what every simulate_fmu run pays besides its steps (extraction, instantiation,
    initialization with the model's construction, freeing, removal of the extracted files)."""
    import fmpy

    table = np.array([(0.0, 0.0), (1e-3, 0.0)], dtype=[("time", float), ("crank_speed", float)])
    walls, cpus = [], []
    for k in range(repeat + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        fmpy.simulate_fmu(str(fmu), stop_time=1e-3, output_interval=1e-3, step_size=1e-3, input=table,
                          start_values={"crank_speed": 0.0}, output=["coupler_mid_strain", "rocker_mid_strain"])
        if k:
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def _reduced_step_time(r: int, n: int = 2000) -> float:
    """Mean wall time [s] of one step of the reduced stepper at 2 ms (the FMU default), no FMI."""
    from linkdamp.cantilever import ReducedStepper

    red = ReducedCantilever(CantileverModel(CantileverParameters(damping_model=1)), r)
    stepper, z = ReducedStepper(red, tol=1e-8), red.static_state(RELEASE_FORCE)
    t0 = time.perf_counter()
    for k in range(n):
        z = stepper.step(z, k * 2e-3, 2e-3, 0.0).z
    return (time.perf_counter() - t0) / n


def step_matrices():
    """(name, F dt balanced) of the models: four-bar (4 el./link, 1 ms) and cantilever (10 el., 1e-4 s)."""
    out = []
    m = FourBarModel()
    motion = CrankMotion(0.0, 1.0, TOP_SPEED, 0.0)
    z = m.quasi_static_state(0.0, motion)
    F, _ = first_order(*m.matrices(0.0, z[:m.n_dof], z[m.n_dof:], motion))
    out.append(("four-bar F dt, 48x48, dt 1 ms", F * 1e-3))
    c = CantileverModel(CantileverParameters(damping_model=1))
    z = c.static_state(RELEASE_FORCE)
    F, _ = first_order(*c.matrices(0.0, z[:c.n_dof], z[c.n_dof:]))
    out.append(("cantilever F dt, 60x60, dt 1e-4 s", F * 1e-4))
    return [(name, scipy.linalg.matrix_balance(A, permute=False)[0]) for name, A in out]


def section_pade(repeat: int) -> list[str]:
    """Our Padé (the paper's (q, j) and the cost selection) against scipy.linalg.expm, in CPU time.

    Each repeat times the three in turn on the same matrix (so that a change of load hits all three),
    `calls` calls each; the ratio is the median over the repeats of the ratios within one repeat.
    """
    reps = max(repeat, 5)
    lines = ["", "### 3. Padé (delta = 1e-16) against scipy.linalg.expm on the models' step matrices", "",
             f"CPU time (time.process_time) per call, median over {reps} repeats [min..max], the three "
             "timed in turn within each repeat; ours / scipy: median of the per-repeat ratios [min..max]; "
             "rel. difference ||ours - scipy||_F / ||scipy||_F; products: matrix products of ours (q, j: "
             "Padé degree, squarings; the solve not counted).", "",
             "| matrix | selection (q, j, products) | ours | scipy | ours / scipy | rel. difference |",
             "|---|---|---|---|---|---|"]
    for name, A in step_matrices():
        calls = max(50, 1000 // reps)
        runs = {"paper": lambda: expm_pade(A), "cost": lambda: expm_pade(A, selection="cost"),
                "scipy": lambda: scipy.linalg.expm(A)}
        # the untimed first call: the cost selection's theta table, caches
        _, by_round = timed_in_turn(list(runs.values()), reps, clock=time.process_time, calls=calls)
        times = {key: list(by_round[:, j]) for j, key in enumerate(runs)}
        ref = scipy.linalg.expm(A)
        b = times["scipy"]
        for key in ("paper", "cost"):
            F, info = expm_pade(A, return_info=True, selection=key)
            diff = np.linalg.norm(F - ref) / np.linalg.norm(ref)
            a = times[key]
            ratios = [x / y for x, y in zip(a, b)]
            lines.append(
                f"| {name} | {key} ({info['q']}, {info['j']}, {info['products']}) | "
                f"{statistics.median(a) * 1e6:.0f} µs [{min(a) * 1e6:.0f}..{max(a) * 1e6:.0f}] | "
                f"{statistics.median(b) * 1e6:.0f} µs [{min(b) * 1e6:.0f}..{max(b) * 1e6:.0f}] | "
                f"{statistics.median(ratios):.2f} [{min(ratios):.2f}..{max(ratios):.2f}] | {diff:.1e} |")
    return lines


def section_elements(repeat: int, quick: bool, out_dir: Path) -> list[str]:
    counts = (2, 4, 8) if quick else (2, 4, 8, 16, 32)
    sim = 0.03
    r = DEFAULT_BASIS_SIZE
    lines = ["", f"### 4. Cost per simulated second against elements per link (model, 200 rpm, dt 1 ms, "
             f"{sim} s runs; the reduced model's construction, once per model, not included)", "",
             f"| elements per link | paper iteration | fast iteration | reduced r = {r}, fast iteration |",
             "|---|---|---|---|"]
    res = {"exponential": [], "forcing": [], "reduced": []}
    for n in counts:
        row = []
        for it in res:
            params = FourBarParameters(elements_per_link=n)
            m = ReducedFourBarModel(params, r) if it == "reduced" else FourBarModel(params)
            iteration = "forcing" if it == "reduced" else it
            _, med, lo, hi = timed(lambda: m.simulate(sim, 1e-3, iteration=iteration), repeat)
            res[it].append(med / sim)
            row.append(f"{med / sim:.3g} s [{lo / sim:.3g}..{hi / sim:.3g}]")
        lines.append(f"| {n} | {row[0]} | {row[1]} | {row[2]} |")
    from .plots import label_axes, new_figure, save_figure

    fig, ax = new_figure(figsize=(5, 3.5))
    for it, label in (("exponential", "paper iteration"), ("forcing", "fast iteration"),
                      ("reduced", f"reduced r = {r}, fast iteration")):
        ax[0, 0].loglog(counts, res[it], "o-", label=label)
    label_axes(ax[0, 0], "elements per link", "wall time per simulated second [s]", grid="both")
    ax[0, 0].legend()
    save_figure(fig, out_dir / "bench_elements.png", dpi=120)
    return lines + [f"\n(plot: {out_dir.name}/bench_elements.png)"]


REVOLUTION = 2.0 * math.pi / TOP_SPEED  # [s]


def second_revolution(run) -> np.ndarray:
    """Peak-to-peak (row 0) and peak |.| (row 1) over the second revolution at 200 rpm of a model run:
    coupler / rocker mid strain, crank torque; shape (2, 3)."""
    after = run["time"] >= REVOLUTION - 1e-12
    return np.array([[np.ptp(run[k][after]), np.abs(run[k][after]).max()]
                     for k in ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")]).T


def reduced_accuracy(heights=(0.0015, 0.002, 0.0025), sizes=(8, 10, 12, 14, 16, 18, 20, 24),
                     speeds=(420.0, 430.0, 440.0, 450.0)) -> list[str]:
    """The reduced model against the full one (dt 1 ms, fast iteration, second revolution at 200 rpm):
    peak-to-peak per height and law, convergence in r, and |Floquet multiplier| near the boundary."""
    from linkdamp.periodic import _Driven, periodic_orbit

    rev = REVOLUTION
    ptp = lambda run: second_revolution(run)[0]  # noqa: E731
    lines = ["", f"### Reduced model (default r = {DEFAULT_BASIS_SIZE}) against the full model (dt 1 ms, fast "
             "iteration; peak-to-peak of the second revolution at 200 rpm)", "",
             "| rocker height | damping | full: coupler / rocker p-p [1e-6] | reduced - full: coupler / rocker / "
             "crank torque |", "|---|---|---|---|"]
    for h in heights:
        for law in (0, 1):
            p = FourBarParameters(rocker_height=h, damping_model=law)
            full = ptp(FourBarModel(p).simulate(2 * rev, 1e-3, iteration="forcing"))
            red = ptp(ReducedFourBarModel(p).simulate(2 * rev, 1e-3, iteration="forcing"))
            e = (red / full - 1.0) * 100.0
            lines.append(f"| {h * 1e3:g} mm | {('linear', 'parabolic')[law]} | {full[0] * 1e6:.3f} / "
                         f"{full[1] * 1e6:.3f} | {e[0]:+.3f} % / {e[1]:+.3f} % / {e[2]:+.3f} % |")
    p = FourBarParameters(rocker_height=heights[0])
    full = ptp(FourBarModel(p).simulate(2 * rev, 1e-3, iteration="forcing"))
    lines += ["", f"Convergence in r, not condensed (rocker {heights[0] * 1e3:g} mm; error of the p-p, coupler / rocker / crank "
              "torque): " + "; ".join(
                  f"r = {r}: " + " / ".join(f"{x:+.4f} %" for x in (ptp(ReducedFourBarModel(
                      p, r, modes_per_angle=24 if r == 24 else 4, condense_above=None).simulate(
                      2 * rev, 1e-3, iteration="forcing"))
                      / full - 1.0) * 100.0) for r in sizes) + "."]
    mus = []
    for rpm in speeds:
        w = rpm * math.pi / 30.0
        mu = []
        for m in (FourBarModel(), ReducedFourBarModel()):
            m.cache_size = 2 * 360 + 8
            mu.append(abs(complex(periodic_orbit(_Driven(m, CrankMotion(0.0, 0.0, w, 0.0)), 2 * math.pi / w,
                                                 360).multipliers[0])))
        mus.append(f"{rpm:g} rpm: {mu[0]:.6f} / {mu[1]:.6f}")
    lines += ["", "Largest |Floquet multiplier| (rocker 2.0 mm, parabolic law, 360 steps per revolution), full / "
              "reduced: " + "; ".join(mus) + "."]
    return lines


def condensation_accuracy(heights=(0.0015, 0.002, 0.0025), steps=(1e-3, 2e-3), ref_dt=2.5e-5) -> list[str]:
    """The reduced model with and without static condensation and the full model against the
    step-converged full model (r = 24 at ref_dt, paper iteration): errors of second_revolution."""
    rev, ptp_peak = REVOLUTION, second_revolution
    lines = ["", f"### Static condensation against the step-converged full model (complete basis at "
             f"{ref_dt * 1e6:g} µs, paper iteration; second revolution at 200 rpm; error of the peak-to-peak "
             "| of the peak: coupler / rocker mid strain / crank torque)", "",
             "| rocker height | model | dt | p-p error | peak error |", "|---|---|---|---|---|"]
    for h in heights:
        p = FourBarParameters(rocker_height=h)
        ref = ptp_peak(ReducedFourBarModel(p, 24, modes_per_angle=24, condense_above=None).simulate(2 * rev, ref_dt))
        for dt in steps:
            for label, run in (("full, paper iteration", lambda: FourBarModel(p).simulate(2 * rev, dt)),
                               ("reduced r = 16, not condensed", lambda: ReducedFourBarModel(
                                   p).simulate(2 * rev, dt, iteration="forcing")),
                               (f"reduced r = 16, condensed above {DEFAULT_CONDENSATION:g} Hz",
                                lambda: ReducedFourBarModel(p, condense_above=DEFAULT_CONDENSATION).simulate(
                                    2 * rev, dt, iteration="forcing"))):
                e = (ptp_peak(run()) / ref - 1.0) * 100.0
                lines.append(f"| {h * 1e3:g} mm | {label} | {dt * 1e3:g} ms | "
                             + " / ".join(f"{x:+.3f} %" for x in e[0]) + " | "
                             + " / ".join(f"{x:+.3f} %" for x in e[1]) + " |")
    return lines


def linkage_fmu_speed(repeat: int = 3, fmu_dir=None, exudyn=(10, 4e-3)) -> list[str]:
    """Section 1's linkage FMU speed rows (FMU_MODES), the model alone at the FMU's defaults (1 and 2 ms) and
    at its coarsest step, the FMI floor and Exudyn at `exudyn` (elements per link, dt [s]) in one run; times
    only (the peaks are printed, the errors are section 1's)."""
    from . import bench_exudyn
    from .fmi import Archive, fmu_path

    fmu = fmu_path("ElasticLinkage", fmu_dir)
    n = round(SCENARIO_END / 1e-3)
    # the model rows step as the FMU does (its start value; the loop rows extract the FMU once anyway)
    reuse = Archive.load(fmu).start_values()["exponential_reuse_tolerance"]
    runs = [(f"ElasticLinkage.fmu, {how}", f"{label}, 1 ms", fn)
            for how, call in (("FMU2Slave loop", linkage_fmu), ("fmpy.simulate_fmu", linkage_simulate_fmu))
            for label, params in FMU_MODES for fn in [lambda call=call, params=params: call(fmu, **params)]]
    runs.append(("ElasticLinkage.fmu, fmpy.simulate_fmu", "defaults, every output recorded, 1 ms",
                 lambda: linkage_simulate_fmu(fmu, record="all")))
    steps = {}   # the model rows' integrator step [s] (the FMU rows': 1 ms)
    for cond, dt in ((DEFAULT_CONDENSATION, 1e-3), (DEFAULT_CONDENSATION, 2e-3), (COARSE_CONDENSATION, 8e-3)):
        runs.append((f"model alone (reduced r = {DEFAULT_BASIS_SIZE}, condensed above {cond:g} Hz)",
                     f"dt {dt * 1e3:g} ms, fast iteration, exponential reuse {reuse:g}, "
                     f"construction included",
                     lambda cond=cond, dt=dt: linkage_model_run(dt, "forcing", reduced=DEFAULT_BASIS_SIZE,
                                                                condense_above=cond, reuse=reuse)))
        steps[len(runs) - 1] = dt
    if bench_exudyn.available():
        el, dt = exudyn
        runs.append((f"Exudyn {bench_exudyn.version()}", exudyn_settings(el, dt), lambda: exudyn_run(el, dt)))
    lines = ["", f"### Linkage FMU speed ({SCENARIO_END:.1f} s simulated, 1 ms communication step; medians of "
             f"{repeat} rounds, each row once per round)", "",
             "| run | settings | wall | real time | wall per step | peak mid strain, coupler / rocker |",
             "|---|---|---|---|---|---|"]
    timings, by_round = timed_in_turn([fn for _, _, fn in runs], repeat)
    for i, ((label, settings, _), (peaks, med, lo, hi)) in enumerate(zip(runs, timings)):
        per = (f"{med / n * 1e6:.0f} µs" if label.startswith("ElasticLinkage") else
               f"{med / round(SCENARIO_END / steps[i]) * 1e6:.0f} µs" if i in steps else "")
        lines.append(f"| {label} | {settings} | {med:.3g} s [{lo:.3g}..{hi:.3g}] | {SCENARIO_END / med:.3g}x | {per} | "
                     f"{peaks[0]:.5g} / {peaks[1]:.5g} |")
    floor = statistics.median(_dc_motor_step_time(fmu_path("DcMotor", fmu_dir)) for _ in range(repeat))
    start_wall, start_cpu = _simulate_start_time(fmu, repeat)
    lines += ["", f"DcMotor.fmu doStep in an FMU2Slave loop (the FMI floor): {floor * 1e6:.0f} µs.",
              f"ElasticLinkage.fmu through fmpy.simulate_fmu for one 1 ms step (what each simulate_fmu run pays "
              f"besides its steps: extraction, instantiation, initialization, freeing, removal): "
              f"{start_wall * 1e3:.1f} ms wall, {start_cpu * 1e3:.1f} ms CPU (medians of {repeat})."]
    exu = [j for j, (label, _, _) in enumerate(runs) if label.startswith("Exudyn")]
    if exu:
        ratios = by_round / by_round[:, exu[0]:exu[0] + 1]
        lines.append("Against Exudyn's wall time, median [min..max] of the rounds' ratios: " + "; ".join(
            f"{label.split(', ')[1]} {settings.removesuffix(', 1 ms')} {np.median(ratios[:, j]):.3g}x "
            f"[{ratios[:, j].min():.3g}..{ratios[:, j].max():.3g}]"
            for j, (label, settings, _) in enumerate(runs) if label.startswith("ElasticLinkage")) + ".")
    return lines


SECTIONS = (1, 2, 3, 4)


def run_bench(out_dir="results/bench", *, repeat: int = 3, quick: bool = False, fmu_dir=None, progress: bool = True,
              sections=SECTIONS):
    """The sections (default all four); prints the table and writes DIR/bench.md. Returns the lines."""
    out_dir = Path(out_dir)
    lines = ["## Benchmark", ""] + header()
    parts = {1: lambda: section_linkage(repeat, quick, fmu_dir), 2: lambda: section_cantilever(repeat, quick, fmu_dir),
             3: lambda: section_pade(repeat), 4: lambda: section_elements(repeat, quick, out_dir)}
    for part in (parts[k] for k in sections):
        new = part()
        if progress:
            print("\n".join(new), flush=True)
        lines += new
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench.md").write_text("\n".join(lines) + "\n")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m harness bench", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/bench", help="folder for bench.md and bench_elements.png")
    ap.add_argument("--repeat", type=int, default=3, help="repeats per row (median and spread)")
    ap.add_argument("--quick", action="store_true", help="coarser references, fewer rows (a smoke run)")
    ap.add_argument("--sections", type=int, nargs="+", choices=SECTIONS, default=list(SECTIONS), metavar="N",
                    help="sections to run, of 1 (linkage), 2 (cantilever), 3 (Padé), 4 (elements); default all")
    ap.add_argument("--reduced-accuracy", action="store_true",
                    help="instead: the reduced linkage model against the full one (accuracy, not time)")
    ap.add_argument("--condensation", action="store_true",
                    help="instead: the reduced linkage model with and without static condensation and the full "
                         "one against the step-converged full model (accuracy, not time; a few minutes)")
    ap.add_argument("--fmu-speed", action="store_true",
                    help="instead: section 1's linkage FMU speed rows alone (defaults, condensation_frequency 0 / "
                         "400 Hz), the model alone, the FMI floor and Exudyn, in one run (times only; about a "
                         "minute idle)")
    args = ap.parse_args(argv)
    instead = (args.fmu_speed and (lambda: linkage_fmu_speed(args.repeat))
               or args.reduced_accuracy and reduced_accuracy or args.condensation and condensation_accuracy)
    if args.fmu_speed or not instead:
        print(header()[0])
    if instead:
        print("\n".join(instead()))
    else:
        run_bench(args.out, repeat=args.repeat, quick=args.quick, sections=args.sections)


if __name__ == "__main__":
    main()
