"""Fig. 5: steady-state mid-length strains of the elastic four-bar (ElasticLinkage FMU at constant
crank speed): the last full revolution, nonlinear (Eq. (2)) against linear damping, checked for
periodicity against the revolution before.
"""
from __future__ import annotations

import math
import time

import numpy as np
from linkdamp.damping import DAMPING_MODELS as MODEL_NAMES

from .report import Result, Section, start
from .results import structured, write_csv

__all__ = ["HEIGHTS", "DEFAULT_OUTPUT_INTERVAL", "linkage_run", "revolution", "run_fourbar"]

HEIGHTS = (0.0015, 0.002, 0.0025)  # rocker heights of Table 4 [m]
DEFAULT_OUTPUT_INTERVAL = 1e-3  # communication step [s] (1.2 deg of crank angle at 200 rpm)
LINKS = ("coupler", "rocker")


def linkage_run(rocker_height, damping_model, stop_time, rpm=200.0, output_interval=DEFAULT_OUTPUT_INTERVAL,
                start_values=None, fmu_dir=None):
    """Constant-speed run of the ElasticLinkage FMU (rocker_height [m], stop_time [s], rpm [1/min]): every output."""
    from .master import simulate

    sv = {"rocker_height": float(rocker_height), "damping_model": int(damping_model),
          "crank_speed": float(rpm) * 2.0 * np.pi / 60.0, **(start_values or {})}
    return simulate("ElasticLinkage", stop_time=stop_time, output_interval=output_interval,
                    start_values=sv, fmu_dir=fmu_dir)


def revolution(result, which=-1, n_grid=721):
    """Full crank revolution [2πm, 2π(m+1)] number `which` (-1 the last) of a result on a crank-angle
    grid: dict(crank_deg [deg], index (samples inside), m, each output on the grid and ``raw_<name>``)."""
    th = np.asarray(result["crank_angle"], dtype=float)
    if np.any(np.diff(th) <= 0):
        raise ValueError("crank_angle must increase (constant positive crank speed)")
    m_last = math.floor(th[-1] / (2 * math.pi) + 1e-9) - 1
    m = m_last + 1 + which
    if 2 * math.pi * m < th[0] - 1e-9:
        raise ValueError(f"the record holds no full revolution number {which} (crank angle "
                         f"{th[0]:.3f} … {th[-1]:.3f} rad)")
    lo, hi = 2 * math.pi * m, 2 * math.pi * (m + 1)
    grid = np.linspace(lo, hi, n_grid)
    inside = (th >= lo - 1e-12) & (th <= hi + 1e-12)
    out = {"crank_deg": np.degrees(grid - lo), "m": m, "index": np.nonzero(inside)[0]}
    for name in result.dtype.names:
        if name == "crank_angle":
            continue
        v = np.asarray(result[name], dtype=float)
        out[name] = np.interp(grid, th, v)
        out[f"raw_{name}"] = v[inside]
    return out


def _p2p(rev, name):
    """Peak-to-peak [1] over a revolution: samples inside plus the interpolated ends."""
    v = np.concatenate((rev[f"raw_{name}"], rev[name][[0, -1]]))
    return float(v.max() - v.min())


def run_fourbar(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
                heights=None, damping_models=(1, 0), rpm=200.0, revolutions=None,
                output_interval=DEFAULT_OUTPUT_INTERVAL, start_values=None):
    """Fig. 5 for each rocker height (options: ``fourbar --help``); numbers: ``cases`` {(height,
    model): {p2p, amplitude, max_abs, periodicity, mean, elapsed_s}}, ``differences`` (first model
    minus second, per height and link), ``explanation`` (the numbers behind the report's reasoning)."""
    from . import plots

    out_dir, t_all = start(out_dir)
    heights = (0.002,) if quick and heights is None else HEIGHTS if heights is None else heights
    revolutions = (2 if quick else 3) if revolutions is None else revolutions
    heights = [float(h) for h in (heights if np.ndim(heights) else [heights])]
    if int(revolutions) < 2:
        raise ValueError(f"revolutions must be >= 2 (steady state and a periodicity check), got {revolutions!r}")
    period = 60.0 / float(rpm)
    stop = int(revolutions) * period
    files, timings, cases, revs, diffs = [], {}, {}, {}, {}
    sec = Section(f"Fig. 5: the elastic four-bar at {rpm:g} rpm (ElasticLinkage FMU)")
    for h in heights:
        for dm in damping_models:
            t0 = time.perf_counter()
            res = linkage_run(h, dm, stop, rpm, output_interval, start_values, fmu_dir)
            name = f"fourbar_h{h * 1e3:g}mm_{MODEL_NAMES[dm]}"
            files.append(write_csv(out_dir / f"{name}.csv", res))
            last, prev = revolution(res, -1), revolution(res, -2)
            c = {k: {} for k in ("p2p", "amplitude", "max_abs", "periodicity", "mean")}
            for lk in LINKS:
                key = f"{lk}_mid_strain"
                c["p2p"][lk] = _p2p(last, key)
                c["amplitude"][lk] = 0.5 * c["p2p"][lk]
                c["max_abs"][lk] = float(np.max(np.abs(last[f"raw_{key}"])))
                c["mean"][lk] = float(np.mean(last[key][:-1]))
                c["periodicity"][lk] = float(np.max(np.abs(last[key] - prev[key])) / c["p2p"][lk])
                for part in ("axial", "bending"):
                    c["p2p"][f"{lk}_{part}"] = _p2p(last, f"{key}_{part}")
            c["p2p"]["crank_torque"] = _p2p(last, "crank_torque")
            c["elapsed_s"] = timings[name] = time.perf_counter() - t0
            cases[(h, dm)], revs[(h, dm)] = c, last
            if progress:
                print(f"[fourbar] h = {h * 1e3:g} mm, {MODEL_NAMES[dm]}: {stop:.3f} s simulated in "
                      f"{timings[name]:.1f} s", flush=True)
        # steady-state revolution as CSV: crank angle first (it is the abscissa of Fig. 5)
        cols = {"crank_angle_deg": revs[(h, damping_models[0])]["crank_deg"]}
        for dm in damping_models:
            for lk in LINKS:
                cols[f"{lk}_mid_strain_{MODEL_NAMES[dm]}"] = revs[(h, dm)][f"{lk}_mid_strain"]
        files.append(write_csv(out_dir / f"fourbar_h{h * 1e3:g}mm_last_revolution.csv",
                               structured(cols, first="crank_angle_deg")))
        label = {dm: f"{MODEL_NAMES[dm]} damping" for dm in damping_models}
        png = plots.fourbar_figure(out_dir / f"fourbar_fig5_h{h * 1e3:g}mm.png",
                                   {label[dm]: revs[(h, dm)]["crank_deg"] for dm in damping_models},
                                   {lk: {label[dm]: revs[(h, dm)][f"{lk}_mid_strain"] for dm in damping_models}
                                    for lk in LINKS}, h, rpm, show=show_plot)
        files.append(png)
        sec.figure(png, f"Fig. 5 reproduced, rocker height {h * 1e3:g} mm: (a) coupler, (b) rocker mid-length "
                        "surface strain over the last full revolution")
        if len(damping_models) >= 2:
            a, b = damping_models[:2]
            diffs[h] = {}
            for lk in LINKS:
                pa, pb = cases[(h, a)]["p2p"][lk], cases[(h, b)]["p2p"][lk]
                pw = float(np.max(np.abs(revs[(h, a)][f"{lk}_mid_strain"] - revs[(h, b)][f"{lk}_mid_strain"])))
                diffs[h][lk] = {"abs": pa - pb, "percent": 100.0 * (pa - pb) / pb,
                                "max_pointwise_abs": pw, "max_pointwise_percent": 100.0 * pw / pb}

    sec.table(["rocker height [mm]", "damping", "coupler p-p [1e-6]", "rocker p-p [1e-6]",
               "coupler axial / bending p-p [1e-6]", "rocker axial / bending p-p [1e-6]", "crank torque p-p [N·m]",
               "periodicity coupler / rocker [%]"],
              [[f"{h * 1e3:g}", MODEL_NAMES[dm], f"{c['p2p']['coupler'] * 1e6:.4f}", f"{c['p2p']['rocker'] * 1e6:.4f}",
                *[f"{c['p2p'][f'{lk}_axial'] * 1e6:.3f} / {c['p2p'][f'{lk}_bending'] * 1e6:.3f}" for lk in LINKS],
                f"{c['p2p']['crank_torque']:.4f}",
                f"{c['periodicity']['coupler'] * 100:.3f} / {c['periodicity']['rocker'] * 100:.3f}"]
               for (h, dm), c in cases.items()],
              f"Peak-to-peak mid-length surface strains over the last revolution "
              f"(of {int(revolutions)}); periodicity = max |last − previous revolution| / p-p")
    tab_cols = {"rocker_height": np.array([h for h, _ in cases]),
                "damping_model": np.array([dm for _, dm in cases]),
                **{f"p2p_{k}": np.array([c["p2p"][k] for c in cases.values()]) for k in next(iter(cases.values()))["p2p"]},
                **{f"periodicity_{lk}": np.array([c["periodicity"][lk] for c in cases.values()]) for lk in LINKS}}
    files.append(write_csv(out_dir / "fourbar_peak_to_peak.csv", structured(tab_cols, first="rocker_height")))
    if diffs:
        a, b = MODEL_NAMES[damping_models[0]], MODEL_NAMES[damping_models[1]]
        sec.table(["rocker height [mm]", "link", f"p-p {a} − {b} [1e-6]", "[% of linear p-p]",
                   "max pointwise |difference| [1e-6]", "[% of p-p]"],
                  [[f"{h * 1e3:g}", lk, f"{d['abs'] * 1e6:+.3e}", f"{d['percent']:+.2e}",
                    f"{d['max_pointwise_abs'] * 1e6:.3e}", f"{d['max_pointwise_percent']:.2e}"]
                   for h, dd in diffs.items() for lk, d in dd.items()],
                  f"Linear–nonlinear differences ({a} minus {b} damping of the rocker)")

    expl = _explain(cases, diffs, heights, damping_models, rpm)
    sec.text(expl["text"])
    out = {"cases": cases, "differences": diffs, "explanation": {k: v for k, v in expl.items() if k != "text"},
           "rpm": rpm, "revolutions": int(revolutions), "output_interval": output_interval,
           "timings": timings}
    return Result(sec, out, files, time.perf_counter() - t_all)


def _explain(cases, diffs, heights, damping_models, rpm):
    """The numbers behind the report's statement on linear vs nonlinear damping, and the statement."""
    from linkdamp.damping import DEFAULT_LINEAR_LOSS, PAPER_PARABOLIC, load_table1
    from linkdamp.fourbar import FourBarModel, FourBarParameters

    tab = load_table1()
    f_crank = rpm / 60.0
    amp = max(c["max_abs"]["rocker"] for c in cases.values())
    amp_c = max(c["max_abs"]["coupler"] for c in cases.values())
    g_amp, g0 = float(PAPER_PARABOLIC(amp)), float(PAPER_PARABOLIC(0.0))
    e_range = np.linspace(0.0, amp, 201)
    law_dev = float(np.max(np.abs(PAPER_PARABOLIC(e_range) / DEFAULT_LINEAR_LOSS - 1.0)))
    models = [FourBarModel(FourBarParameters(rocker_height=h)) for h in heights]
    f1 = [float(m.natural_frequencies(th, 1)[0]) for m in models for th in np.linspace(0, 2 * np.pi, 13)[:-1]]
    f1_min, f1_max = min(f1), max(f1)
    r1, eta = f_crank / f1_min, DEFAULT_LINEAR_LOSS
    phase1 = eta * r1 / (1.0 - r1 ** 2)
    per_max = max(max(c["periodicity"].values()) for c in cases.values())
    max_pct = max((abs(d["percent"]) for dd in diffs.values() for d in dd.values()), default=float("nan"))
    max_pw = max((d["max_pointwise_percent"] for dd in diffs.values() for d in dd.values()), default=float("nan"))
    info = {"max_rocker_strain": amp, "max_coupler_strain": amp_c,
            "ratio_to_table1_min_strain": amp / float(tab.strain.min()),
            "eq2_at_rocker_strain": g_amp, "eq2_at_zero": g0, "linear_loss_factor": DEFAULT_LINEAR_LOSS,
            "loss_factor_ratio": g_amp / DEFAULT_LINEAR_LOSS, "max_law_difference": law_dev,
            "first_frequency_hz": (f1_min, f1_max), "damping_phase_first_harmonic_rad": phase1,
            "crank_frequency_hz": f_crank, "frequency_ratio": f1_min / f_crank,
            "max_p2p_difference_percent": max_pct, "max_periodicity": per_max, "max_pointwise_difference_percent": max_pw}
    if max_pw < 1.0:
        head = (f"What the model shows: the linear and the nonlinear (Eq. (2)) damping give the same strains to "
                f"{max_pct:.1e} % in peak-to-peak and {max_pw:.1e} % of the peak-to-peak pointwise, for every "
                f"rocker height — not the large difference the paper reports for Fig. 5(a). Why, from these "
                f"numbers:\n\n")
    else:
        head = (f"What the model shows: linear and nonlinear (Eq. (2)) damping differ by up to {max_pct:.2f} % in "
                f"peak-to-peak and {max_pw:.2f} % of the peak-to-peak pointwise. The numbers behind it:\n\n")
    text = (head +
        f"- The strains are small: the largest mid-length surface strain is {amp:.3g} in the rocker and "
        f"{amp_c:.3g} in the coupler, {info['ratio_to_table1_min_strain']:.2f} × the smallest strain of "
        f"Table 1 ({tab.strain.min():.4g}). Eq. (2) is nearly flat there: g({amp:.2g}) = {g_amp:.5f} against "
        f"g(0) = {g0:.5f}, and the linear model's constant loss factor is {DEFAULT_LINEAR_LOSS:.5f}: over "
        f"[0, {amp:.2g}] the two laws differ by {100 * law_dev:.1f} % of the loss factor at most.\n"
        f"- The response is quasi-static: the mechanism's first natural frequency is {f1_min:.2f}–{f1_max:.2f} Hz "
        f"over the cycle, {info['frequency_ratio']:.1f} × the crank frequency {f_crank:.2f} Hz; the strains follow "
        f"the inertia loads of the rigid-body motion through the stiffness. For harmonic n at r = n·f_crank/f1 "
        f"the damping (c = η k/ω) shifts the phase by about η·r/(1 − r²) and the magnitude by a relative "
        f"(η·r)²/2 — for n = 1: {phase1:.1e} rad and {(eta * r1) ** 2 / 2:.1e}. A change of the loss factor by "
        f"{100 * law_dev:.1f} % changes these by that fraction: about {phase1 * law_dev:.0e} of the strain, "
        f"against {max_pw / 100:.0e} of the peak-to-peak measured pointwise.\n"
        f"- Only the rocker's law changes between the two runs; the steel coupler keeps its constant loss factor, "
        f"so the coupler strain (Fig. 5(a)) can change only through the rocker.\n\n"
        f"With the consistent quasi-static start-up the last revolution repeats the one before to "
        f"{100 * per_max:.2g} % of the peak-to-peak (periodicity column), so little start-up ringing is left whose "
        f"decay the damping law could change. A large difference "
        f"between the models would need strains in the range where Eq. (2) departs from the constant, "
        f"~1e-3 and above (g(1e-3) = {float(PAPER_PARABOLIC(1e-3)):.4f}, extrapolated beyond Table 1), "
        f"or a response near resonance.")
    return {**info, "text": text}
