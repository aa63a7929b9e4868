"""Figures and the findings of the speed and design sweep: sweep_resonance.png, sweep_stability.png,
sweep_difference.png and sweep_findings.md (.html): where the damping model matters, where the
linkage cannot run, against Fig. 5(a).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
from linkdamp.damping import DAMPING_MODELS as MODEL_NAMES, DAMPING_READINGS as READING_NAMES

from .plots import label_axes, new_figure, save_figure
from .report import Section, write_report
from .sweep import _bool as _b

__all__ = ["write_figures_and_report"]

THRESHOLDS = (0.01, 0.05, 0.10)


def _f(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _curve(rows, h, s, m, r, col):
    ks = sorted(k for k in rows if k[1] == h and k[2] == s and k[3] == m and k[4] == r)
    x = np.array([k[0] for k in ks])
    y = np.array([_f(rows[k][col]) if _b(rows[k]["stable"]) else math.nan for k in ks])
    return x, y, np.array([_b(rows[k]["stable"]) for k in ks], dtype=bool)


def _largest(d):
    """The larger |relative difference| of coupler and rocker of a differences() entry."""
    return max(abs(d["diff_coupler"]), abs(d["diff_rocker"]))


def _ranges(x, flags):
    """Speed intervals [a, b] where flags hold (midpoints between samples as edges)."""
    n, out = len(x), []
    for flag, run in itertools.groupby(range(n), key=lambda k: bool(flags[k])):
        if flag:
            run = list(run)
            i, j = run[0], run[-1]
            out.append((float(x[i] if i == 0 else 0.5 * (x[i - 1] + x[i])),
                        float(x[j] if j == n - 1 else 0.5 * (x[j] + x[j + 1]))))
    return out


def _fmt_ranges(rs):
    return ", ".join(f"{a:.0f}–{b:.0f}" for a, b in rs) if rs else "none"


def _resonance_figure(out, rows, heights, models):
    fig, axes = new_figure(2, len(heights), figsize=(4.6 * len(heights), 7.0))
    for j, h in enumerate(heights):
        for i, link in enumerate(("coupler", "rocker")):
            ax = axes[i][j]
            x0, _, st0 = _curve(rows, h, True, 0, 0, f"p2p_{link}")
            for a, b in _ranges(x0, ~st0):
                ax.axvspan(a, b, color="0.85", lw=0)
            for m, r in models:
                x, y, _ = _curve(rows, h, True, m, r, f"p2p_{link}")
                if x.size:
                    ax.semilogy(x, 1e6 * y, lw=1.0, label=f"{MODEL_NAMES[m]}" + ("" if m == 0 else
                                                                                   f", {READING_NAMES[r]}"))
            xk, yk, _ = _curve(rows, h, False, 0, 0, f"p2p_{link}")
            if xk.size:
                ax.semilogy(xk, 1e6 * yk, "k--", lw=0.8, label="linear, classic KED (no K_G)")
            label_axes(ax, "crank speed [rpm]", "peak-to-peak mid strain [µε]",
                       f"{link}, rocker {1e3 * h:.1f} mm (K_G on; dashed: off)", grid="both")
    axes[0][0].legend(fontsize=7, title="grey: unstable (|μ| ≥ 1)", title_fontsize=7)
    return save_figure(fig, Path(out) / "sweep_resonance.png")


def _map(rows, heights, value):
    """Values over (height, speed) on the union of the speeds, each family at its nearest speed."""
    rpms = sorted({k[0] for k in rows if k[1] in heights and k[2]})
    Z = np.full((len(heights), len(rpms)), np.nan)
    for i, h in enumerate(heights):
        own = np.array(sorted({k[0] for k in rows if k[1] == h and k[2] and k[3] == 0}))
        if not own.size:
            continue
        for j, x in enumerate(rpms):
            Z[i, j] = value(float(own[np.argmin(np.abs(own - x))]), h)
    return np.array(rpms), Z


def _maps(out, rows, diffs, heights):
    if len(heights) < 2:
        return []
    H = 1e3 * np.array(heights)
    x, Z = _map(rows, heights, lambda x, h: _f(rows.get((x, h, True, 0, 0), {}).get("max_multiplier")))
    fig, axes = new_figure(1, 1, figsize=(8.0, 4.2))
    ax = axes[0][0]
    pc = ax.pcolormesh(x, H, np.log10(Z), shading="nearest", cmap="viridis")
    fig.colorbar(pc, ax=ax, label="log10 largest |μ| per revolution [1]")
    if np.nanmin(Z) < 1 < np.nanmax(Z):
        ax.contour(x, H, Z, levels=[1.0], colors="r", linewidths=1.2)
    label_axes(ax, "crank speed [rpm]", "rocker height [mm]", grid=None)
    ax.set_title("Floquet stability, linear damping, geometric stiffness on (red: |μ| = 1)", fontsize=9)
    figs = [save_figure(fig, Path(out) / "sweep_stability.png")]

    def dv(x, h):
        return _largest(diffs[(x, h, True, 1, 0)]) if (x, h, True, 1, 0) in diffs else math.nan
    x, D = _map(rows, heights, dv)
    fig, axes = new_figure(1, 1, figsize=(8.0, 4.2))
    ax = axes[0][0]
    pc = ax.pcolormesh(x, H, np.log10(np.maximum(D, 1e-8)), shading="nearest", cmap="magma", vmin=-6, vmax=0)
    fig.colorbar(pc, ax=ax, label="log10 max |p2p_parabolic / p2p_linear − 1| [1]")
    label_axes(ax, "crank speed [rpm]", "rocker height [mm]",
               "linear vs parabolic (amplitude reading) damping; blank: unstable", grid=None)
    figs.append(save_figure(fig, Path(out) / "sweep_difference.png"))
    return figs


def write_figures_and_report(out, rows, diffs, grid, res):
    """Write the figures and sweep_findings.md (.html): {"figures", "report", "section"}."""
    out = Path(out)
    heights = sorted({round(float(h), 7) for h in grid["heights"]})
    models = [tuple(m) for m in grid["models"]]
    figs = [_resonance_figure(out, rows, heights, models)]
    cont = sorted({k[1] for k in rows if k[2] and k[3] == 0})
    figs += _maps(out, rows, diffs, cont)
    sec = Section("Speed and design sweep: where nonlinear damping matters, where the linkage cannot run")
    sec.text(f"{len(rows)} rows (one per point and model); steps per revolution {grid['steps_per_rev']}; "
             f"this run computed {res['computed']} of them in {res['seconds']:.0f} s on "
             f"{res.get('workers') or 'the given scheduler'} worker(s) (the others were in sweep_rows.csv). "
             "Difference = p2p_nonlinear / p2p_linear − 1 of the peak-to-peak mid strain, "
             "coupler or rocker, whichever is larger.")
    table = []
    for h in sorted({k[1] for k in rows}):
        for s in (True, False):
            x, _, st = _curve(rows, h, s, 0, 0, "p2p_coupler")
            if not x.size:
                continue
            rs = _ranges(x, ~st)
            onset, what = "—", "—"
            if rs:
                i = int(np.argmax(~st))
                r = rows[(x[i], h, s, 0, 0)]
                onset = f"{0.5 * (x[i - 1] + x[i]):.0f}" if i else f"≤ {x[0]:.0f}"
                what = f"{r['kind']}, {r['mode_link']} mode {r['mode_index']}, |μ| = {_f(r['max_multiplier']):.3g}"
            table.append([f"{1e3 * h:.2f}", "on" if s else "off", _fmt_ranges(rs), onset, what])
    sec.table(["rocker [mm]", "stiffening", "unstable speeds [rpm]", "first onset [rpm]", "kind, mode at onset"],
              table, "Speeds where the linkage cannot run (largest |μ| ≥ 1; linear damping)")
    table = []
    for h in sorted({k[1] for k in rows}):
        for s in sorted({k[2] for k in rows}, reverse=True):
            for m, r in models:
                ks = sorted(k for k in diffs if k[1] == h and k[2] == s and k[3] == m and k[4] == r)
                if m == 0 or not ks:
                    continue
                x = np.array([k[0] for k in ks])
                d = np.array([_largest(diffs[k]) for k in ks])
                i = int(np.argmax(d))
                table.append([f"{1e3 * h:.1f}", "on" if s else "off", f"{MODEL_NAMES[m]}, {READING_NAMES[r]}"]
                             + [_fmt_ranges(_ranges(x, d > t)) for t in THRESHOLDS]
                             + [f"{100 * d[i]:.3g} % at {x[i]:.0f} rpm"])
    sec.table(["rocker [mm]", "stiffening", "model, reading", "> 1 % [rpm]", "> 5 % [rpm]", "> 10 % [rpm]",
               "largest difference"], table, "Where the damping model changes the strains")
    above = sorted({(k[0], k[1]) for k, v in rows.items() if v.get("table1") == "above"})
    within = sorted({(k[0], k[1]) for k, v in rows.items() if v.get("table1") == "within"})
    lim = [k for k, v in rows.items() if _b(v["stable"]) and (
        _f(v["max_strain_coupler"]) > _f(v["elastic_limit_coupler"])
        or _f(v["max_strain_rocker"]) > _f(v["elastic_limit_rocker"]))]
    sec.text(f"- stable points with the rocker's strain amplitude inside Table 1's range: {len(within)} "
             f"(speed, height) pairs; above it (the fitted laws extrapolated): {len(above)}"
             + (f", from {min(a[0] for a in above):.0f} rpm" if above else "") + ";\n"
             f"- stable rows with a mid-length strain beyond the assumed elastic limit "
             f"(linkdamp.periodic.ELASTIC_LIMIT_STRESS): {len(lim)}"
             + (f" (speeds {min(k[0] for k in lim):.0f}–{max(k[0] for k in lim):.0f} rpm)" if lim else "") + ".")
    k200 = [k for k in diffs if abs(k[0] - 200.0) < 1e-6 and k[2] and k[3] == 1 and k[4] == 0]
    if k200:
        d = max(_largest(diffs[k]) for k in k200)
        sec.text(f"Against the paper's Fig. 5(a): at 200 rpm (parabolic vs linear, amplitude reading, stiffening "
                 f"on) the largest difference of the peak-to-peak mid strains is {100 * d:.2g} %, against the "
                 "large difference the paper shows there: the response is quasi-static and the rocker's strain "
                 "amplitude lies below Table 1's range. The difference grows only at resonances (a crank "
                 "harmonic on a mode), tabulated above.")
    for png in figs:
        sec.figure(png, Path(png).stem.replace("_", " "))
    md, _ = write_report(out, [sec], title="Speed and design sweep", name="sweep_findings")
    return {"figures": [str(p) for p in figs], "report": str(md), "section": sec}
