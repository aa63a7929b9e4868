"""Fig. 3 and the closed loop to Table 1: the DampedCantilever FMU released from a tip load P (Sec. 6.1).

The root strain, low-passed to the first mode (zero-phase Butterworth at 2 f1), gives the decay
envelope of Fig. 3 from its extrema, and the loss factor as Table 1 was measured from the
logarithmic decrement of same-sign peaks, η = ln(A_k/A_{k+2})/π; both against Table 1, Eq. (2)
and the first-mode prediction ``linkdamp.damping.effective_loss_factor``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from linkdamp.damping import DAMPING_MODELS as MODEL_NAMES, DAMPING_READINGS as READING_NAMES

from .report import Result, Section, start
from .results import structured, write_csv

__all__ = ["TABLE1_LOADS", "DEFAULT_OUTPUT_INTERVAL", "release_run", "first_mode_signal", "find_peaks",
           "decay_envelope", "log_decrement", "loss_factor_at", "predicted_envelope", "run_cantilever"]

TABLE1_LOADS = (0.8, 1.0, 1.2, 1.4, 1.6)  # [N]
DEFAULT_OUTPUT_INTERVAL = 2.5e-4  # communication step [s]: 41 samples per first-mode period


def case_label(model, reading):
    """Label of a damping case, e.g. 'parabolic, amplitude reading'."""
    return "linear" if model == 0 else f"{MODEL_NAMES[model]}, {READING_NAMES[reading]} reading"


def release_run(load, stop_time, damping_model=1, damping_reading=0,
                output_interval=DEFAULT_OUTPUT_INTERVAL, start_values=None, fmu_dir=None):
    """Release from P = load [N] over stop_time [s]: structured array (time, root_strain, tip_displacement)."""
    from .master import simulate

    sv = {"initial_tip_force": float(load), "tip_force": 0.0, "damping_model": int(damping_model),
          "damping_reading": int(damping_reading), **(start_values or {})}
    return simulate("DampedCantilever", stop_time=stop_time, output_interval=output_interval,
                    start_values=sv, outputs=["root_strain", "tip_displacement"], fmu_dir=fmu_dir)


def dominant_frequency(t, y):
    """Frequency [Hz] from the zero crossings of the record's second half (the higher modes gone)."""
    s = np.signbit(y)
    i = np.nonzero(s[1:] != s[:-1])[0]
    zc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    zc = zc[zc >= t[0] + 0.5 * (t[-1] - t[0])] if zc.size > 8 else zc
    if zc.size < 3:
        raise ValueError("record too short: fewer than 3 zero crossings of the root strain")
    return 0.5 * (zc.size - 1) / (zc[-1] - zc[0])


def first_mode_signal(t, y, f1=None, cutoff_ratio=2.0, order=4):
    """(y1, f1): y (equidistant t [s]) low-passed at cutoff_ratio·f1 [Hz] with zero phase, and f1."""
    from scipy.signal import butter, sosfiltfilt

    f1 = dominant_frequency(t, y) if f1 is None else f1
    fs = 1.0 / (t[1] - t[0])
    wn = cutoff_ratio * f1 / (0.5 * fs)
    if not 0.0 < wn < 1.0:
        raise ValueError(f"output interval too long for the first mode: cutoff {cutoff_ratio * f1:.4g} Hz "
                         f"must be below the Nyquist frequency {0.5 * fs:.4g} Hz")
    pad = min(y.size - 1, int(round(3 * fs / f1)))
    return sosfiltfilt(butter(order, wn, output="sos"), y, padtype="even", padlen=pad), float(f1)


def find_peaks(t, y, f1):
    """Extrema (peak_time [s], peak_value [1]) of a signal oscillating at f1 [Hz]: the sampled ones a
    quarter period apart, refined as a sinusoid from the three samples around; a release at t[0] first."""
    from scipy.signal import find_peaks as sampled_peaks

    h = t[1] - t[0]
    gap = max(1, int(0.25 / (f1 * h)))
    i = np.sort(np.concatenate([sampled_peaks(y, height=0.0, distance=gap)[0],
                                sampled_peaks(-y, height=0.0, distance=gap)[0]]))
    ym, y0, yp = y[i - 1], y[i], y[i + 1]
    sine = (ym - yp) / (2.0 * math.sin(2.0 * math.pi * f1 * h))
    value = np.copysign(np.hypot(y0, sine), y0)
    theta = np.where(y0 > 0, np.arctan2(sine, y0), np.arctan2(-sine, -y0))
    time_ = t[i] - theta / (2.0 * math.pi * f1)
    if abs(y[0]) >= abs(y[1]):
        time_, value = np.concatenate(([t[0]], time_)), np.concatenate(([y[0]], value))
    return time_, value


def decay_envelope(t, y, f1=None, skip_periods=2.0):
    """dict(time, envelope = |peaks| [1], f1, signal) of the first mode, without the last
    skip_periods periods (filter edge)."""
    y1, f1 = first_mode_signal(t, y, f1)
    pt, pv = find_peaks(t, y1, f1)
    keep = pt <= t[-1] - skip_periods / f1
    return {"time": pt[keep], "envelope": np.abs(pv[keep]), "f1": f1, "signal": y1}


def log_decrement(peak_time, envelope):
    """Successive same-sign peaks: dict(time (mid) [s], amplitude sqrt(A_k A_{k+2}), delta =
    ln(A_k / A_{k+2}), eta = delta / pi), shape (m - 2,) each."""
    a0, a2 = envelope[:-2], envelope[2:]
    d = np.log(a0 / a2)
    return {"time": 0.5 * (peak_time[:-2] + peak_time[2:]), "amplitude": np.sqrt(a0 * a2),
            "delta": d, "eta": d / math.pi}


def loss_factor_at(strain, peak_time, envelope, f1, window=3.0):
    """Loss factor [1] at the amplitudes `strain` [1]: eta = -d ln A/dt / (pi f1) from a local line
    over the peaks within ±window periods of where the envelope passes each; nan outside."""
    strain = np.atleast_1d(np.asarray(strain, dtype=float))
    out = np.full(strain.shape, np.nan)
    la = np.log(envelope)
    order = np.argsort(-envelope)  # decreasing amplitude ~ increasing time
    for k, e in enumerate(strain):
        if not (envelope.min() <= e <= envelope.max()):
            continue
        tc = np.interp(-math.log(e), -la[order], peak_time[order])
        sel = np.abs(peak_time - tc) <= window / f1
        if sel.sum() >= 4:
            out[k] = -np.polyfit(peak_time[sel] - tc, la[sel], 1)[0] / (math.pi * f1)
    return out


def predicted_envelope(law, reading, a0, f1, times):
    """Envelope [1] at times [s] from dA/dt = -pi f1 eta_eff(A) A with A(times[0]) = a0 (law: a
    linkdamp LossFactorLaw, reading "amplitude" | "instantaneous")."""
    from scipy.integrate import solve_ivp
    from linkdamp.damping import effective_loss_factor

    f = lambda t, a: -math.pi * f1 * effective_loss_factor(law, max(a[0], 0.0), reading) * a
    return solve_ivp(f, (times[0], times[-1]), [a0], t_eval=times, rtol=1e-10, atol=1e-16).y[0]


def _law(model, reading):
    from linkdamp.damping import make_law
    return make_law(model, reading=READING_NAMES[reading])


def _interp_log(t, tp, env):
    """Envelope at times t by interpolating ln(envelope) over the peak times."""
    return np.exp(np.interp(t, tp, np.log(env), left=np.nan, right=np.nan))


def _analyse(res, load, skip_start_periods=3.0):
    """Envelope, decrements and first-mode share (extrapolated to the release) of one run."""
    from linkdamp.damping import specimen_root_strain

    t = np.asarray(res["time"], dtype=float)
    y = np.asarray(res["root_strain"], dtype=float)
    env = decay_envelope(t, y)
    f1 = env["f1"]
    keep = env["time"] >= skip_start_periods / f1
    tp, ev = env["time"][keep], env["envelope"][keep]
    sel = tp <= tp[0] + 8.0 / f1
    a_release = float(np.exp(np.polyval(np.polyfit(tp[sel], np.log(ev[sel]), 1), 0.0)))
    static = float(abs(y[0])) if abs(y[0]) > 0 else float(specimen_root_strain(load))
    return {"time": t, "strain": y, "signal": env["signal"], "f1": f1, "peak_time": tp, "envelope": ev,
            "all_peak_time": env["time"], "all_envelope": env["envelope"], "decrement": log_decrement(tp, ev),
            "first_mode_amplitude_at_release": a_release, "static_root_strain": static,
            "first_mode_share": a_release / static}


def run_cantilever(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
                   loads=None, stop_time=None, output_interval=DEFAULT_OUTPUT_INTERVAL, models=(0, 1, 2),
                   identify=None, start_values=None, window=3.0):
    """Fig. 3 per load (options: ``cantilever --help``) and the loss factor re-identified from a release
    at max(loads). numbers: ``fig3``, ``ordering`` (per load), ``identification`` (per case),
    ``reproduces_table1`` (the case of the smallest RMS against Table 1), ``timings``."""
    from linkdamp.damping import effective_loss_factor

    from . import plots

    out_dir, t_all = start(out_dir)
    loads = ((0.8,) if quick else (1.6,)) if loads is None else loads
    stop_time = (0.3 if quick else 1.2) if stop_time is None else stop_time
    identify = (((1, 0),) if quick else ((1, 0), (1, 1), (3, 0), (3, 1))) if identify is None else identify
    loads = [float(p) for p in (loads if np.ndim(loads) else [loads])]
    bad = [p for p in loads if not any(math.isclose(p, q) for q in TABLE1_LOADS)]
    if bad:
        raise ValueError(f"loads must be among Table 1's {TABLE1_LOADS} [N], got {bad}")
    files, timings, runs = [], {}, {}

    def run(load, model, reading):
        if (load, model, reading) not in runs:
            t0 = time.perf_counter()
            res = release_run(load, stop_time, model, reading, output_interval, start_values, fmu_dir)
            name = f"cantilever_P{load:g}_{MODEL_NAMES[model]}" + ("" if model == 0 else f"_{READING_NAMES[reading]}")
            files.append(write_csv(out_dir / f"{name}.csv", res))
            runs[(load, model, reading)] = _analyse(res, load)
            timings[name] = time.perf_counter() - t0
            if progress:
                print(f"[cantilever] P = {load:g} N, {case_label(model, reading)}: "
                      f"{stop_time:g} s simulated in {timings[name]:.1f} s", flush=True)
        return runs[(load, model, reading)]

    sec = Section("Fig. 3 and Table 1 closed: the cantilever release test (DampedCantilever FMU)")
    out = {"fig3": {}, "ordering": {}, "identification": {}, "loads": loads, "stop_time": stop_time,
           "output_interval": output_interval}
    for load in loads:  # Fig. 3, and the envelopes' ordering at the end against the loss factors'
        cases = {case_label(m, 0): (m, 0) for m in models}
        data = {lab: run(load, m, r) for lab, (m, r) in cases.items()}
        png = plots.cantilever_decay_figure(
            out_dir / f"cantilever_fig3_P{load:g}.png",
            {lab: {"time": d["time"], "strain": d["strain"], "peak_time": d["all_peak_time"],
                   "envelope": d["all_envelope"]} for lab, d in data.items()}, load, show=show_plot)
        files.append(png)
        env_rows = {"time": np.concatenate([d["all_peak_time"] for d in data.values()]),
                    "envelope": np.concatenate([d["all_envelope"] for d in data.values()]),
                    "case": np.concatenate([[lab] * d["all_envelope"].size for lab, d in data.items()])}
        files.append(write_csv(out_dir / f"cantilever_envelopes_P{load:g}.csv", structured(env_rows)))
        t_ref = max(d["peak_time"][0] for d in data.values())
        t_cmp = min(d["peak_time"][-1] for d in data.values())
        per = {}
        for lab, (m, r) in cases.items():
            d, law = data[lab], _law(m, r)
            a_ref = float(_interp_log(t_ref, d["peak_time"], d["envelope"]))
            per[lab] = {k: d[k] for k in ("f1", "first_mode_share", "first_mode_amplitude_at_release",
                                          "static_root_strain")}
            per[lab].update(envelope_ref=a_ref, envelope_end=float(_interp_log(t_cmp, d["peak_time"], d["envelope"])),
                            predicted_envelope_end=float(predicted_envelope(law, READING_NAMES[r], a_ref, d["f1"],
                                                                            np.array([t_ref, t_cmp]))[-1]),
                            eta_eff_at_ref=float(effective_loss_factor(law, a_ref, READING_NAMES[r])))
        meas = {lab: v["envelope_end"] for lab, v in per.items()}
        pred = {lab: v["predicted_envelope_end"] for lab, v in per.items()}
        order_m, order_p = sorted(meas, key=meas.get), sorted(pred, key=pred.get)
        out["fig3"][load] = per
        out["ordering"][load] = {"t_ref": t_ref, "time": t_cmp, "measured": order_m, "predicted": order_p,
                                 "agrees": order_m == order_p, "envelopes": meas, "predicted_envelopes": pred}
        sec.figure(png, f"Fig. 3 reproduced: release from P = {load:g} N — root strain of the first case, "
                        "and the decay envelopes (first-mode peaks) of each damping model")
        sec.table(["case", "f1 [Hz]", f"envelope at {t_ref:.3f} s [1e-3]", "η_eff there (first mode)",
                   f"envelope at {t_cmp:.3f} s [1e-3]", "predicted from η_eff [1e-3]", "difference [%]"],
                  [[lab, f"{v['f1']:.3f}", f"{v['envelope_ref'] * 1e3:.5f}", f"{v['eta_eff_at_ref']:.6f}",
                    f"{v['envelope_end'] * 1e3:.5f}", f"{v['predicted_envelope_end'] * 1e3:.5f}",
                    f"{100 * (v['envelope_end'] / v['predicted_envelope_end'] - 1):+.3f}"]
                   for lab, v in per.items()],
                  f"P = {load:g} N: envelopes measured from the FMU runs against the first-mode prediction "
                  "dA/dt = −π f1 η_eff(A) A (linkdamp.damping.effective_loss_factor)")
        mean = {k: np.mean([v[k] for v in per.values()]) for k in next(iter(per.values()))}
        sec.text(f"P = {load:g} N: at the end of the record the envelopes are ordered (lowest first) "
                 f"{' < '.join(order_m)}; the effective loss factors imply {' < '.join(order_p)} — "
                 f"{'the same ordering' if order_m == order_p else 'a DIFFERENT ordering'}. At release the "
                 f"first mode carries {mean['first_mode_share']:.3f} × the static root strain P·L·(h/2)/(E·I) "
                 f"({mean['first_mode_amplitude_at_release'] * 1e3:.4f}e-3 vs "
                 f"{mean['static_root_strain'] * 1e3:.4f}e-3): the higher "
                 "bending modes, excited by the release, make up the rest at the root and decay within "
                 "~0.1 s.")
    if identify:
        _identification(sec, out, files, run, max(loads), identify, stop_time, window, out_dir, show_plot)
    out["timings"] = timings
    return Result(sec, out, files, time.perf_counter() - t_all)


def _identification(sec, out, files, run, p_id, identify, stop_time, window, out_dir, show_plot):
    """The loss factor re-identified from the decays of a release from p_id [N]: CSVs, figure, tables."""
    from linkdamp.damping import PAPER_PARABOLIC, effective_loss_factor, load_table1

    from . import plots

    tab = load_table1()
    ids, simulated, predicted, rows_s = out["identification"], {}, {}, []
    e_fine = np.linspace(0.1e-3, 0.42e-3, 100)
    scatter = float(np.mean(tab.trial_std))
    for m, r in identify:
        lab, d, law, reading = case_label(m, r), run(p_id, m, r), _law(m, r), READING_NAMES[r]
        ld = d["decrement"]
        eta_t = loss_factor_at(tab.strain, d["peak_time"], d["envelope"], d["f1"], window)
        pred_t = np.asarray(effective_loss_factor(law, tab.strain, reading))
        pred_s = np.asarray(effective_loss_factor(law, ld["amplitude"], reading))
        cov = np.isfinite(eta_t)
        rms = float(np.sqrt(np.mean((eta_t[cov] - tab.average[cov]) ** 2))) if cov.any() else math.nan
        ids[lab] = {"eta_at_table_strain": eta_t, "predicted_at_table_strain": pred_t,
                    "max_rel_diff_vs_predicted": float(np.nanmax(np.abs(eta_t / pred_t - 1))) if cov.any() else math.nan,
                    "successive_max_rel_diff_vs_predicted": float(np.max(np.abs(ld["eta"] / pred_s - 1))),
                    "rms_vs_table1": rms, "rms_over_trial_std": rms / scatter, "covered": cov,
                    "amplitude_range": (float(ld["amplitude"].min()), float(ld["amplitude"].max())),
                    "decrement_time": ld["time"], "decrement_amplitude": ld["amplitude"],
                    "decrement_eta": ld["eta"], "decrement_eta_predicted": pred_s}
        simulated[lab] = (ld["amplitude"], ld["eta"])
        predicted[lab] = (e_fine, np.asarray(effective_loss_factor(law, e_fine, reading)))
        rows_s.append(structured({"time": ld["time"], "amplitude": ld["amplitude"], "delta": ld["delta"],
                                  "eta": ld["eta"], "eta_predicted": pred_s,
                                  "case": np.array([lab] * ld["eta"].size)}))
    files.append(write_csv(out_dir / "cantilever_loss_factor_decrements.csv", np.concatenate(rows_s)))
    tcols = {"strain": tab.strain, "table1_average": tab.average, "table1_trial_std": tab.trial_std,
             "eq2": PAPER_PARABOLIC(tab.strain)}
    for lab, info in ids.items():
        key = lab.replace(", ", "_").replace(" reading", "").replace(" ", "_")
        tcols[f"eta_{key}"] = info["eta_at_table_strain"]
        tcols[f"eta_predicted_{key}"] = info["predicted_at_table_strain"]
    files.append(write_csv(out_dir / "cantilever_loss_factor_table1.csv", structured(tcols, first="strain")))
    png = plots.loss_factor_figure(out_dir / "cantilever_loss_factor.png", tab.strain, tab.average,
                                   tab.trial_std, (e_fine, PAPER_PARABOLIC(e_fine)), simulated,
                                   predicted, show=show_plot)
    files.append(png)
    best = min(ids, key=lambda k: ids[k]["rms_vs_table1"] if np.isfinite(ids[k]["rms_vs_table1"]) else np.inf)
    out["reproduces_table1"], out["trial_scatter"] = best, scatter
    sec.text(f"Loss factor re-identified from the simulated decay (release from {p_id:g} N, "
             f"{stop_time:g} s): logarithmic decrement of successive same-sign first-mode peaks, "
             "η = δ_log/π, against the root-strain amplitude at those peaks; at Table 1's strains "
             f"from a local fit of ln A over ±{window:g} periods.")
    sec.figure(png, "Re-identified loss factor (dots: successive peaks) over Table 1 and Eq. (2); "
                    "dashed: first-mode prediction of each case")
    pct = lambda v: "—" if not np.isfinite(v) else f"{v * 100:.4f}"
    sec.table(["strain [1e-3]", "Table 1 [%]", "trial std [%]", "Eq. (2) [%]"]
              + [h for lab in ids for h in (f"{lab}: simulated [%]", "predicted [%]")],
              [[f"{tab.strain[i] * 1e3:.4f}", pct(tab.average[i]), pct(tab.trial_std[i]),
                pct(PAPER_PARABOLIC(tab.strain[i]))]
               + [c for v in ids.values() for c in (pct(v["eta_at_table_strain"][i]),
                                                    pct(v["predicted_at_table_strain"][i]))]
               for i in range(tab.strain.size)],
              "Loss factor at Table 1's strains: simulated (from the FMU decay) and predicted "
              "(first-mode effective loss factor), against Table 1 and Eq. (2)")
    sec.table(["case", "RMS vs Table 1 [%]", "RMS / mean trial std", "max |sim/pred − 1| [%]",
               "strains covered"],
              [[lab, f"{v['rms_vs_table1'] * 100:.5f}", f"{v['rms_over_trial_std']:.2f}",
                f"{v['max_rel_diff_vs_predicted'] * 100:.3f}", f"{int(v['covered'].sum())}/5"]
               for lab, v in ids.items()],
              f"Which reading reproduces Table 1: RMS difference against the printed averages, relative "
              f"to the trials' scatter (mean sample std {scatter * 100:.4f} %)")
    sec.text("\n".join(f"- {lab}: RMS {v['rms_vs_table1'] * 100:.4f} % = {v['rms_over_trial_std']:.2f} × the "
                       f"trial scatter; simulated within {v['max_rel_diff_vs_predicted'] * 100:.2f} % of its "
                       "first-mode prediction" for lab, v in ids.items()))
    b = ids[best]
    tied = out["best_cases"] = [k for k in ids if ids[k]["rms_vs_table1"] <= 1.05 * b["rms_vs_table1"]]
    floor = float(np.sqrt(np.mean((np.polyval(np.polyfit(tab.strain, tab.average, 2), tab.strain)
                                   - tab.average) ** 2)))
    sem = scatter / math.sqrt(tab.trials.shape[1])
    sec.text(f"Verdict: **{' and '.join(tied)}** reproduce{'s' if len(tied) == 1 else ''} Table 1 best, "
             f"RMS {b['rms_vs_table1'] * 100:.4f} % = {b['rms_over_trial_std']:.2f} × the trial scatter"
             f"{' (within it)' if b['rms_over_trial_std'] <= 1 else ' (NOT within it)'}; the standard error "
             f"of a five-trial mean is {sem * 100:.4f} %. No parabola can do better than the least-squares "
             f"parabola of Table 1 itself, whose RMS residual is {floor * 100:.4f} % (Table 2's δ/√5).")
    par_a, par_i = ids.get("parabolic, amplitude reading"), ids.get("parabolic, instantaneous reading")
    if par_a is not None and par_i is not None:
        def span(v):
            e = v["eta_at_table_strain"][v["covered"]]
            return (e.max() - e.min()) * 100 if e.size else math.nan
        sec.text(f"Why: over Table 1's strains the measured loss factor spans "
                 f"{(tab.average.max() - tab.average.min()) * 100:.4f} % (printed "
                 f"averages). Eq. (2) applied pointwise with the amplitude reading gives a span of "
                 f"{span(par_a):.4f} %: the amplitude dependence survives, diluted, since most of the "
                 f"specimen is less strained than its root, the strain that labels Table 1. With the "
                 f"instantaneous reading the span is {span(par_i):.4f} %: g is sampled mostly where "
                 f"the strain rate, hence the dissipation, is largest, i.e. near zero strain, and the "
                 f"loss factor is nearly flat. The identified local law is fitted so that the "
                 f"specimen's first-mode loss factor is the least-squares parabola of Table 1 "
                 f"(linkdamp.damping.identified_local_law).")
