"""Fig. 3 and the closed loop to Table 1: the DampedCantilever FMU released from a tip load P.

The release test (Sec. 6.1): ``initial_tip_force = P`` (the beam starts in
static equilibrium under it), ``tip_force = 0``. For each damping model the
FMU is run by fmpy and its ``root_strain`` analysed:

1. First-mode signal: the root strain of the released beam carries its higher
   bending modes too (at the root they make ~15 % of the static strain at
   release and die out within ~0.1 s). They are removed with a zero-phase
   Butterworth low-pass at 2 f1 (even padding: every mode starts as a cosine);
   a linear filter maps e^(s t) to c(s) e^(s t), so the decay rate of the first
   mode is kept.
2. Peaks: every extremum of the first-mode signal (scipy.signal.find_peaks), its amplitude from the three
   samples around it by the exact formula for a sinusoid of the measured
   frequency (A² = y0² + ((y₋ − y₊)/(2 sin ωh))²).
3. Decay envelope: |peak| against peak time (Fig. 3).
4. Loss factor: logarithmic decrement of successive same-sign peaks (one
   period apart), δ = ln(A_k/A_{k+2}), η = δ/π, at the amplitude
   sqrt(A_k A_{k+2}); this is how Table 1 was measured. Compared with Table 1
   at its strains (local regression of η over ±`window` periods), with Eq. (2)
   and with the first-mode prediction `linkdamp.damping.effective_loss_factor`.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .report import Result, Section
from .results import structured, write_csv

__all__ = ["TABLE1_LOADS", "DEFAULT_OUTPUT_INTERVAL", "release_run", "first_mode_signal", "find_peaks",
           "decay_envelope", "log_decrement", "loss_factor_at", "predicted_envelope", "run_cantilever"]

#: Table 1's loads [N].
TABLE1_LOADS = (0.8, 1.0, 1.2, 1.4, 1.6)
#: Communication step [s]: 41 samples per period of the first mode (96.6 Hz).
DEFAULT_OUTPUT_INTERVAL = 2.5e-4
MODEL_NAMES = {0: "linear", 1: "parabolic", 2: "exponential", 3: "identified"}
READING_NAMES = {0: "amplitude", 1: "instantaneous"}


def case_label(model, reading):
    """Label of a damping case, e.g. 'parabolic, amplitude reading'."""
    if model == 0:
        return "linear"
    return f"{MODEL_NAMES[model]}, {READING_NAMES[reading]} reading"


# ---------------------------------------------------------------- simulation

def release_run(load, stop_time, damping_model=1, damping_reading=0,
                output_interval=DEFAULT_OUTPUT_INTERVAL, start_values=None, fmu_dir=None):
    """Release test with the DampedCantilever FMU: structured array (time, root_strain, tip_displacement).

    load : float  P [N] (initial_tip_force; tip_force = 0 throughout)
    stop_time [s], output_interval [s] (communication step); start_values: further parameters.
    """
    from .master import simulate

    sv = {"initial_tip_force": float(load), "tip_force": 0.0, "damping_model": int(damping_model),
          "damping_reading": int(damping_reading)}
    sv.update(start_values or {})
    return simulate("DampedCantilever", stop_time=stop_time, output_interval=output_interval,
                    start_values=sv, outputs=["root_strain", "tip_displacement"], fmu_dir=fmu_dir)


# ------------------------------------------------------------------ analysis

def _zero_crossings(t, y):
    """Times [s] of sign changes of y, linearly interpolated; shape (m,)."""
    s = np.signbit(y)
    i = np.nonzero(s[1:] != s[:-1])[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def dominant_frequency(t, y):
    """Frequency [Hz] from the zero crossings of the second half of the record (higher modes gone)."""
    zc = _zero_crossings(t, y)
    zc = zc[zc >= t[0] + 0.5 * (t[-1] - t[0])] if zc.size > 8 else zc
    if zc.size < 3:
        raise ValueError("record too short: fewer than 3 zero crossings of the root strain")
    return 0.5 * (zc.size - 1) / (zc[-1] - zc[0])


def first_mode_signal(t, y, f1=None, cutoff_ratio=2.0, order=4):
    """(y1, f1): y low-passed at cutoff_ratio·f1 [Hz] with zero phase, and f1 [Hz].

    t : ndarray, shape (n,) equidistant [s]; y : shape (n,) [1].
    """
    from scipy.signal import butter, sosfiltfilt

    if f1 is None:
        f1 = dominant_frequency(t, y)
    fs = 1.0 / (t[1] - t[0])
    wn = cutoff_ratio * f1 / (0.5 * fs)
    if not 0.0 < wn < 1.0:
        raise ValueError(f"output interval too long for the first mode: cutoff {cutoff_ratio * f1:.4g} Hz "
                         f"must be below the Nyquist frequency {0.5 * fs:.4g} Hz")
    sos = butter(order, wn, output="sos")
    pad = min(y.size - 1, int(round(3 * fs / f1)))
    return sosfiltfilt(sos, y, padtype="even", padlen=pad), float(f1)


def find_peaks(t, y, f1):
    """Extrema of an oscillating signal: (peak_time [s], peak_value [1]), shape (m,) each.

    The sampled maxima and minima (scipy.signal.find_peaks, at least a quarter period apart),
    each refined from the three samples around it by the formula exact for a sinusoid of
    f1 [Hz]; a release at t[0] (zero velocity) is the first extremum.
    """
    from scipy.signal import find_peaks as sampled_peaks

    h = t[1] - t[0]
    phi = 2.0 * math.pi * f1 * h
    gap = max(1, int(0.25 / (f1 * h)))
    i = np.sort(np.concatenate([sampled_peaks(y, height=0.0, distance=gap)[0],
                                sampled_peaks(-y, height=0.0, distance=gap)[0]]))
    ym, y0, yp = y[i - 1], y[i], y[i + 1]
    sine = (ym - yp) / (2.0 * math.sin(phi))
    value = np.copysign(np.hypot(y0, sine), y0)
    theta = np.where(y0 > 0, np.arctan2(sine, y0), np.arctan2(-sine, -y0))
    time_ = t[i] - theta / (2.0 * math.pi * f1)
    if abs(y[0]) >= abs(y[1]):
        time_, value = np.concatenate(([t[0]], time_)), np.concatenate(([y[0]], value))
    return time_, value


def decay_envelope(t, y, f1=None, skip_periods=2.0):
    """Decay envelope of the first mode: dict(time, envelope, f1, signal); envelope = |peaks| [1].

    skip_periods : periods dropped at the end of the record (filter edge).
    """
    y1, f1 = first_mode_signal(t, y, f1)
    pt, pv = find_peaks(t, y1, f1)
    keep = pt <= t[-1] - skip_periods / f1
    return {"time": pt[keep], "envelope": np.abs(pv[keep]), "f1": f1, "signal": y1}


def log_decrement(peak_time, envelope):
    """Successive same-sign peaks: dict(time, amplitude, delta, eta), shape (m - 2,) each.

    delta = ln(A_k / A_{k+2}) [1] over one period, eta = delta / pi [1], amplitude
    sqrt(A_k A_{k+2}) [1], time the mid time [s].
    """
    a0, a2 = envelope[:-2], envelope[2:]
    d = np.log(a0 / a2)
    return {"time": 0.5 * (peak_time[:-2] + peak_time[2:]), "amplitude": np.sqrt(a0 * a2),
            "delta": d, "eta": d / math.pi}


def loss_factor_at(strain, peak_time, envelope, f1, window=3.0):
    """Loss factor [1] at given amplitudes [1] from the decay: eta = -2 d ln A/dt / (2 pi f1).

    Local least-squares line of ln A against time over the peaks within ±window
    periods of where the envelope passes each strain; nan outside the record.
    """
    strain = np.atleast_1d(np.asarray(strain, dtype=float))
    out = np.full(strain.shape, np.nan)
    la = np.log(envelope)
    order = np.argsort(-envelope)  # decreasing amplitude ~ increasing time
    for k, e in enumerate(strain):
        if not (envelope.min() <= e <= envelope.max()):
            continue
        tc = np.interp(-math.log(e), -la[order], peak_time[order])
        sel = np.abs(peak_time - tc) <= window / f1
        if sel.sum() < 4:
            continue
        slope = np.polyfit(peak_time[sel] - tc, la[sel], 1)[0]
        out[k] = -slope / (math.pi * f1)
    return out


def predicted_envelope(law, reading, a0, f1, times):
    """Envelope [1] predicted from the first-mode effective loss factor: dA/dt = -pi f1 eta_eff(A) A.

    law : linkdamp LossFactorLaw; reading : "amplitude" | "instantaneous";
    a0 : amplitude at times[0] [1]; f1 [Hz]; times : shape (n,) increasing [s].
    """
    from scipy.integrate import solve_ivp
    from linkdamp.damping import effective_loss_factor

    f = lambda t, a: -math.pi * f1 * effective_loss_factor(law, max(a[0], 0.0), reading) * a
    sol = solve_ivp(f, (times[0], times[-1]), [a0], t_eval=times, rtol=1e-10, atol=1e-16)
    return sol.y[0]


# ------------------------------------------------------------------ scenario

def _law(model, reading):
    from linkdamp.damping import make_law
    return make_law(model, reading=READING_NAMES[reading])


def _interp_log(t, tp, env):
    """Envelope at times t by interpolating ln(envelope) over the peak times."""
    return np.exp(np.interp(t, tp, np.log(env), left=np.nan, right=np.nan))


def _analyse(res, load, skip_start_periods=3.0):
    """Envelope, decrements and first-mode share of one release result."""
    t = np.asarray(res["time"], dtype=float)
    y = np.asarray(res["root_strain"], dtype=float)
    env = decay_envelope(t, y)
    f1 = env["f1"]
    keep = env["time"] >= skip_start_periods / f1
    tp, ev = env["time"][keep], env["envelope"][keep]
    ld = log_decrement(tp, ev)
    # first-mode root-strain amplitude extrapolated back to the release, against the static strain
    from linkdamp.damping import specimen_root_strain
    sel = tp <= tp[0] + 8.0 / f1
    c = np.polyfit(tp[sel], np.log(ev[sel]), 1)
    a_release = float(np.exp(np.polyval(c, 0.0)))
    static = float(abs(y[0])) if abs(y[0]) > 0 else float(specimen_root_strain(load))
    return {"time": t, "strain": y, "signal": env["signal"], "f1": f1, "peak_time": tp, "envelope": ev,
            "all_peak_time": env["time"], "all_envelope": env["envelope"], "decrement": ld,
            "first_mode_amplitude_at_release": a_release, "static_root_strain": static,
            "first_mode_share": a_release / static}


def run_cantilever(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
                   loads=None, stop_time=None, output_interval=DEFAULT_OUTPUT_INTERVAL, models=(0, 1, 2),
                   identify=None, start_values=None, window=3.0):
    """Fig. 3 and the re-identified loss factor from the DampedCantilever FMU (fmpy).

    loads : loads P [N] released (any of Table 1's 0.8…1.6; a Fig. 3 per load; None: 1.6, quick 0.8)
    stop_time [s] (None: 1.2, quick 0.3), output_interval [s] (communication step)
    models : damping_model numbers of Fig. 3 (reading 0), e.g. (0, 1, 2)
    identify : (damping_model, damping_reading) cases re-identified from a release at max(loads)
        (None: 1:0 1:1 3:0 3:1; quick: 1:0)
    start_values : further FMU parameters (e.g. {"elements": 10, "internal_step": 2.5e-4})
    window : periods either side for the loss factor at Table 1's strains

    numbers: ``fig3`` {load: {case: {f1, first_mode_share, envelope_end, ...}}},
    ``ordering`` {load: {time, measured, predicted, agrees, envelopes, predicted_envelopes}},
    ``identification`` {case: {eta_at_table_strain, predicted_at_table_strain,
    max_rel_diff_vs_predicted, rms_vs_table1, rms_over_trial_std, covered}},
    ``reproduces_table1`` (the case with the smallest RMS), ``timings`` {run: s}.
    """
    from linkdamp.damping import PAPER_PARABOLIC, effective_loss_factor, load_table1

    from . import plots

    t_all = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loads = ((0.8,) if quick else (1.6,)) if loads is None else loads
    stop_time = (0.3 if quick else 1.2) if stop_time is None else stop_time
    identify = (((1, 0),) if quick else ((1, 0), (1, 1), (3, 0), (3, 1))) if identify is None else identify
    loads = [float(p) for p in (loads if np.ndim(loads) else [loads])]
    bad = [p for p in loads if not any(math.isclose(p, q) for q in TABLE1_LOADS)]
    if bad:
        raise ValueError(f"loads must be among Table 1's {TABLE1_LOADS} [N], got {bad}")
    tab = load_table1()
    files, timings, runs = [], {}, {}

    def run(load, model, reading):
        key = (load, model, reading)
        if key not in runs:
            t0 = time.perf_counter()
            res = release_run(load, stop_time, model, reading, output_interval, start_values, fmu_dir)
            name = f"cantilever_P{load:g}_{MODEL_NAMES[model]}" + ("" if model == 0 else f"_{READING_NAMES[reading]}")
            files.append(write_csv(out_dir / f"{name}.csv", res))
            runs[key] = _analyse(res, load)
            timings[name] = time.perf_counter() - t0
            if progress:
                print(f"[cantilever] P = {load:g} N, {case_label(model, reading)}: "
                      f"{stop_time:g} s simulated in {timings[name]:.1f} s", flush=True)
        return runs[key]

    sec = Section("Fig. 3 and Table 1 closed: the cantilever release test (DampedCantilever FMU)")
    out = {"fig3": {}, "ordering": {}, "identification": {}, "loads": loads, "stop_time": stop_time,
           "output_interval": output_interval}

    # ---------------- Fig. 3 per load
    for load in loads:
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
        # envelope ordering at the end of the record vs the ordering the loss factors imply
        t_ref = max(d["peak_time"][0] for d in data.values())
        t_cmp = min(d["peak_time"][-1] for d in data.values())
        meas, pred, per = {}, {}, {}
        for lab, (m, r) in cases.items():
            d = data[lab]
            a_ref = float(_interp_log(t_ref, d["peak_time"], d["envelope"]))
            meas[lab] = float(_interp_log(t_cmp, d["peak_time"], d["envelope"]))
            pred[lab] = float(predicted_envelope(_law(m, r), READING_NAMES[r], a_ref, d["f1"],
                                                 np.array([t_ref, t_cmp]))[-1])
            per[lab] = {"f1": d["f1"], "first_mode_share": d["first_mode_share"],
                        "first_mode_amplitude_at_release": d["first_mode_amplitude_at_release"],
                        "static_root_strain": d["static_root_strain"], "envelope_ref": a_ref,
                        "envelope_end": meas[lab], "predicted_envelope_end": pred[lab],
                        "eta_eff_at_ref": float(effective_loss_factor(_law(m, r), a_ref, READING_NAMES[r]))}
        order_m = sorted(meas, key=meas.get)
        order_p = sorted(pred, key=pred.get)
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
        share = np.mean([v["first_mode_share"] for v in per.values()])
        sec.text(f"P = {load:g} N: at the end of the record the envelopes are ordered (lowest first) "
                 f"{' < '.join(order_m)}; the effective loss factors imply {' < '.join(order_p)} — "
                 f"{'the same ordering' if order_m == order_p else 'a DIFFERENT ordering'}. At release the "
                 f"first mode carries {share:.3f} × the static root strain P·L·(h/2)/(E·I) "
                 f"({np.mean([v['first_mode_amplitude_at_release'] for v in per.values()]) * 1e3:.4f}e-3 vs "
                 f"{np.mean([v['static_root_strain'] for v in per.values()]) * 1e3:.4f}e-3): the higher "
                 "bending modes, excited by the release, make up the rest at the root and decay within "
                 "~0.1 s.")

    # ---------------- re-identification from a release at the largest load
    if identify:
        p_id = max(loads)
        simulated, predicted, rows_t, rows_s = {}, {}, [], []
        e_fine = np.linspace(0.1e-3, 0.42e-3, 100)
        scatter = float(np.mean(tab.trial_std))
        for m, r in identify:
            lab = case_label(m, r)
            d = run(p_id, m, r)
            law = _law(m, r)
            ld = d["decrement"]
            eta_t = loss_factor_at(tab.strain, d["peak_time"], d["envelope"], d["f1"], window)
            pred_t = np.asarray(effective_loss_factor(law, tab.strain, READING_NAMES[r]))
            pred_s = np.asarray(effective_loss_factor(law, ld["amplitude"], READING_NAMES[r]))
            cov = np.isfinite(eta_t)
            rms = float(np.sqrt(np.mean((eta_t[cov] - tab.average[cov]) ** 2))) if cov.any() else math.nan
            info = {"eta_at_table_strain": eta_t, "predicted_at_table_strain": pred_t,
                    "max_rel_diff_vs_predicted": float(np.nanmax(np.abs(eta_t / pred_t - 1))) if cov.any() else math.nan,
                    "successive_max_rel_diff_vs_predicted": float(np.max(np.abs(ld["eta"] / pred_s - 1))),
                    "rms_vs_table1": rms, "rms_over_trial_std": rms / scatter,
                    "covered": cov, "amplitude_range": (float(ld["amplitude"].min()), float(ld["amplitude"].max())),
                    "decrement_time": ld["time"], "decrement_amplitude": ld["amplitude"],
                    "decrement_eta": ld["eta"], "decrement_eta_predicted": pred_s}
            out["identification"][lab] = info
            simulated[lab] = (ld["amplitude"], ld["eta"])
            predicted[lab] = (e_fine, np.asarray(effective_loss_factor(law, e_fine, READING_NAMES[r])))
            rows_s.append(structured({"time": ld["time"], "amplitude": ld["amplitude"], "delta": ld["delta"],
                                      "eta": ld["eta"], "eta_predicted": pred_s,
                                      "case": np.array([lab] * ld["eta"].size)}))
        files.append(write_csv(out_dir / "cantilever_loss_factor_decrements.csv", np.concatenate(rows_s)))
        ids = out["identification"]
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
        out["reproduces_table1"] = best
        out["trial_scatter"] = scatter
        sec.text(f"Loss factor re-identified from the simulated decay (release from {p_id:g} N, "
                 f"{stop_time:g} s): logarithmic decrement of successive same-sign first-mode peaks, "
                 "η = δ_log/π, against the root-strain amplitude at those peaks; at Table 1's strains "
                 f"from a local fit of ln A over ±{window:g} periods.")
        sec.figure(png, "Re-identified loss factor (dots: successive peaks) over Table 1 and Eq. (2); "
                        "dashed: first-mode prediction of each case")
        hdr = ["strain [1e-3]", "Table 1 [%]", "trial std [%]", "Eq. (2) [%]"]
        for lab in ids:
            hdr += [f"{lab}: simulated [%]", "predicted [%]"]
        rows = []
        for i in range(tab.strain.size):
            row = [f"{tab.strain[i] * 1e3:.4f}", f"{tab.average[i] * 100:.4f}", f"{tab.trial_std[i] * 100:.4f}",
                   f"{PAPER_PARABOLIC(tab.strain[i]) * 100:.4f}"]
            for info in ids.values():
                v = info["eta_at_table_strain"][i]
                row += ["—" if not np.isfinite(v) else f"{v * 100:.4f}",
                        f"{info['predicted_at_table_strain'][i] * 100:.4f}"]
            rows.append(row)
        sec.table(hdr, rows, "Loss factor at Table 1's strains: simulated (from the FMU decay) and predicted "
                             "(first-mode effective loss factor), against Table 1 and Eq. (2)")
        sec.table(["case", "RMS vs Table 1 [%]", "RMS / mean trial std", "max |sim/pred − 1| [%]",
                   "strains covered"],
                  [[lab, f"{v['rms_vs_table1'] * 100:.5f}", f"{v['rms_over_trial_std']:.2f}",
                    f"{v['max_rel_diff_vs_predicted'] * 100:.3f}", f"{int(v['covered'].sum())}/5"]
                   for lab, v in ids.items()],
                  f"Which reading reproduces Table 1: RMS difference against the printed averages, relative "
                  f"to the trials' scatter (mean sample std {scatter * 100:.4f} %)")
        b = ids[best]
        lines = [f"- {lab}: RMS {v['rms_vs_table1'] * 100:.4f} % = {v['rms_over_trial_std']:.2f} × the trial "
                 f"scatter; simulated within {v['max_rel_diff_vs_predicted'] * 100:.2f} % of its first-mode "
                 "prediction" for lab, v in ids.items()]
        sec.text("\n".join(lines))
        tied = [k for k in ids if ids[k]["rms_vs_table1"] <= 1.05 * b["rms_vs_table1"]]
        out["best_cases"] = tied
        floor = float(np.sqrt(np.mean((np.polyval(np.polyfit(tab.strain, tab.average, 2), tab.strain)
                                       - tab.average) ** 2)))
        sem = scatter / math.sqrt(tab.trials.shape[1])
        sec.text(f"Verdict: **{' and '.join(tied)}** reproduce{'s' if len(tied) == 1 else ''} Table 1 best, "
                 f"RMS {b['rms_vs_table1'] * 100:.4f} % = {b['rms_over_trial_std']:.2f} × the trial scatter"
                 f"{' (within it)' if b['rms_over_trial_std'] <= 1 else ' (NOT within it)'}; the standard error "
                 f"of a five-trial mean is {sem * 100:.4f} %. No parabola can do better than the least-squares "
                 f"parabola of Table 1 itself, whose RMS residual is {floor * 100:.4f} % (Table 2's δ/√5).")
        par_a = ids.get("parabolic, amplitude reading")
        par_i = ids.get("parabolic, instantaneous reading")
        if par_a is not None and par_i is not None:
            def span(v):
                e = v["eta_at_table_strain"][v["covered"]]
                return (e.max() - e.min()) * 100 if e.size else math.nan
            t_span = (tab.average.max() - tab.average.min()) * 100
            sec.text(f"Why: over Table 1's strains the measured loss factor spans {t_span:.4f} % (printed "
                     f"averages). Eq. (2) applied pointwise with the amplitude reading gives a span of "
                     f"{span(par_a):.4f} %: the amplitude dependence survives, diluted, since most of the "
                     f"specimen is less strained than its root, the strain that labels Table 1. With the "
                     f"instantaneous reading the span is {span(par_i):.4f} %: g is sampled mostly where "
                     f"the strain rate, hence the dissipation, is largest, i.e. near zero strain, and the "
                     f"loss factor is nearly flat. The identified local law is fitted so that the "
                     f"specimen's first-mode loss factor is the least-squares parabola of Table 1 "
                     f"(linkdamp.damping.identified_local_law).")
    out["timings"] = timings
    return Result(sec, out, files, time.perf_counter() - t_all)
