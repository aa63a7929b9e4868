"""Figures of the harness, every axis labelled with its unit: each function draws the numbers it is
given into one PNG (on an Agg canvas; pyplot only for ``show=True``) and returns its path.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["new_figure", "label_axes", "save_figure", "table1_figure", "pade_figure", "cantilever_decay_figure",
           "loss_factor_figure", "fourbar_figure", "cosim_runup_figures",
           "ssp_masters_figure"]

DPI = 110


def new_figure(nrows=1, ncols=1, figsize=(7.0, 4.5), show=False, **subplot_kw):
    """(fig, axes as a 2-D array) on an Agg canvas, or a pyplot figure when show is True."""
    if show:
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(nrows, ncols, figsize=figsize, squeeze=False, **subplot_kw)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        fig = Figure(figsize=figsize)
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def label_axes(ax, xlabel=None, ylabel=None, title=None, legend=None, grid="major"):
    """Axis labels (with units), title, grid ("major", "both" or None) and a legend of that font size."""
    ax.set(**{k: v for k, v in (("xlabel", xlabel), ("ylabel", ylabel), ("title", title)) if v is not None})
    if grid:
        ax.grid(True, which=grid, alpha=0.3)
    if legend is not None:
        ax.legend(fontsize=legend)


def save_figure(fig, path, show=False, dpi=DPI):
    """Write fig to path (PNG), show it if asked, and release it; returns the Path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    if show:
        import matplotlib.pyplot as plt
        plt.show()
        plt.close(fig)
    return path


def table1_figure(path, strain, average, trial_std, curves, residuals, show=False):
    """Fig. 1: loss factor against strain with fitted curves {label: (eps, v)}, residuals below."""
    fig, ax = new_figure(2, 1, figsize=(7.0, 6.0), show=show, sharex=True,
                         gridspec_kw={"height_ratios": [3, 1.4]})
    a, r = ax[0, 0], ax[1, 0]
    a.errorbar(strain * 1e3, average * 100, yerr=trial_std * 100, fmt="ko", capsize=4,
               label="Table 1: printed average (bars: trial std, ddof=1)")
    for (label, (e, v)), style in zip(curves.items(), ("-", "--", ":", "-.")):
        a.plot(e * 1e3, v * 100, style, label=label)
    label_axes(a, None, "loss factor v [%]", "Fig. 1: loss factor of Al-33Zn-6Si against root strain amplitude", 8)
    width = 0.004
    for k, (label, res) in enumerate(residuals.items()):
        r.bar(strain * 1e3 + (k - 0.5) * width, res * 100, width=width, label=label)
    r.axhline(0.0, color="k", lw=0.8)
    label_axes(r, "root strain amplitude ε [10⁻³]", "residual [%]", legend=8)
    return save_figure(fig, path, show)


def pade_figure(path, q, bound, printed, measured, show=False):
    """Table 3: measured relative errors {label: per q} against q, with the bound and the printed δ."""
    fig, ax = new_figure(show=show)
    a = ax[0, 0]
    a.semilogy(q, bound, "k-o", label="bound 2^(3-2q)(q!)²/((2q)!(2q+1)!)")
    a.semilogy(q, printed, "ks", mfc="none", ms=8, label="Table 3 (printed δ)")
    for (label, err), m in zip(measured.items(), ("v", "^", "d", "x", "+", "*")):
        a.semilogy(q, np.maximum(err, 1e-18), m + "--", label=label)
    a.axhline(np.finfo(float).eps, color="grey", lw=0.8, ls=":", label="machine epsilon")
    label_axes(a, "Padé degree q [-]", "relative error ‖e_Padé − e_scipy‖₁ / ‖e_scipy‖₁ [-]",
               "Table 3: Padé precision on the four-bar's step matrices", 7, "both")
    return save_figure(fig, path, show)


def cantilever_decay_figure(path, runs, load, show=False):
    """Fig. 3: root strain, the decay envelopes {label: dict(time, strain, peak_time, envelope)} and
    their ratios to the first."""
    fig, ax = new_figure(3, 1, figsize=(8.0, 9.0), show=show,
                         gridspec_kw={"height_ratios": [1, 1.3, 1]})
    a, b, c = ax[0, 0], ax[1, 0], ax[2, 0]
    ref_label, first = next(iter(runs.items()))
    a.plot(first["time"], first["strain"] * 1e3, lw=0.4, color="0.4")
    label_axes(a, "time t [s]", "root strain ε [10⁻³]",
               f"Fig. 3: release from P = {load:g} N — root strain ({ref_label})")
    for label, r in runs.items():
        b.plot(r["peak_time"], r["envelope"] * 1e3, "-", lw=1.2, label=label)
        ratio = r["envelope"] / np.exp(np.interp(r["peak_time"], first["peak_time"], np.log(first["envelope"])))
        c.plot(r["peak_time"], (ratio - 1.0) * 100, "-", lw=1.2, label=label)
    label_axes(b, "time t [s]", "decay envelope |ε| at peaks [10⁻³]",
               "Envelopes of the decay (first-mode peaks of the root strain)", 8)
    label_axes(c, "time t [s]", f"envelope / {ref_label} − 1 [%]", f"Envelopes relative to {ref_label}", 8)
    return save_figure(fig, path, show)


def loss_factor_figure(path, table_strain, table_average, table_std, eq2, simulated, predicted,
                       show=False):
    """Re-identified loss factors {label: (amplitude, eta)} over Table 1 and Eq. (2), with predictions."""
    fig, ax = new_figure(figsize=(8.0, 5.5), show=show)
    a = ax[0, 0]
    a.errorbar(table_strain * 1e3, table_average * 100, yerr=table_std * 100, fmt="ko", capsize=4,
               label="Table 1 (bars: trial std)", zorder=5)
    a.plot(eq2[0] * 1e3, eq2[1] * 100, "k-", lw=1.5, label="Eq. (2)")
    for what, style, curves in (("simulated", dict(ls="", marker=".", ms=3), simulated),
                                ("predicted", dict(ls="--", lw=1.0), predicted)):
        for k, (label, (e, v)) in enumerate(curves.items()):
            a.plot(e * 1e3, v * 100, color=f"C{k}", label=f"{what}: {label}", **style)
    label_axes(a, "root strain amplitude ε [10⁻³]", "loss factor η = δ_log/π [%]",
               "Loss factor re-identified from the simulated release test", 7)
    return save_figure(fig, path, show)


def fourbar_figure(path, crank_deg, series, height, rpm, show=False):
    """Fig. 5: mid strains {link: {label: strain}} of coupler and rocker against crank angle {label: [deg]}."""
    fig, ax = new_figure(2, 1, figsize=(8.0, 7.0), show=show, sharex=True)
    titles = {"coupler": "(a) middle point of link 5 (coupler)",
              "rocker": "(b) middle point of rocker 6"}
    for a, (link, curves) in zip(ax[:, 0], series.items()):
        for (label, y), ls in zip(curves.items(), ("-", "--", ":", "-.")):
            a.plot(crank_deg[label], y * 1e6, ls, lw=1.4, label=label)
        label_axes(a, None, "mid-length surface strain [10⁻⁶]", titles.get(link, link), 8)
    ax[1, 0].set_xlabel("crank angle θ [deg]")
    ax[1, 0].set_xlim(0, 360)
    ax[1, 0].set_xticks(np.arange(0, 361, 45))
    fig.suptitle(f"Fig. 5: steady-state strains at {rpm:g} rpm, rocker height {height * 1e3:g} mm")
    return save_figure(fig, path, show)


def cosim_runup_figures(out_dir, runup, steady, by_cs, by_c, show=False):
    """The run-up against time and its last revolution against crank angle; two PNG paths."""
    from .motor_linkage import RPM
    from .signals import last_revolutions

    files = []
    t = runup["time"]
    fig, ax = new_figure(4, 1, figsize=(9, 10), show=show, sharex=True)
    ax = ax[:, 0]
    ax[0].plot(t, runup["motor.speed"] * RPM)
    ax[0].axhline(steady["mean_speed_rpm"], color="k", lw=0.8, ls="--",
                  label=f"mean of last revolution {steady['mean_speed_rpm']:.2f} rpm")
    ax[1].plot(t, runup["motor.current"])
    ax[2].plot(t, runup["linkage.crank_torque"], label="crank torque (linkage)")
    ax[3].plot(t, runup["linkage.coupler_mid_strain"] * 1e6, label="coupler mid")
    ax[3].plot(t, runup["linkage.rocker_mid_strain"] * 1e6, label="rocker mid")
    for a, y in zip(ax, ("crank speed [rpm]", "armature current [A]", "torque at the crank [N·m]",
                         "surface strain [µε]")):
        label_axes(a, None, y, grid=None, legend=None if a is ax[1] else 10)
    ax[3].set_xlabel("time [s]")
    fig.suptitle("DcMotor + ElasticLinkage: run-up from rest at constant voltage")
    files.append(save_figure(fig, out_dir / "cosim_runup_time.png", show))

    fig, ax = new_figure(3, 1, figsize=(9, 9), show=show, sharex=True)
    ax = ax[:, 0]
    sl = last_revolutions(runup["linkage.crank_angle"])
    deg = np.degrees(np.mod(runup["linkage.crank_angle"][sl], 2 * math.pi))
    order = np.argsort(deg)
    ax[0].plot(deg[order], runup["motor.speed"][sl][order] * RPM, ".", ms=2)
    label_axes(ax[0], None, "crank speed [rpm]", "last revolution of the run-up", grid=None)
    ax[1].plot(by_cs["angle_deg"], by_cs["crank_torque"], label="co-simulation")
    ax[1].plot(by_c["angle_deg"], by_c["crank_torque"], "--", label="constant speed")
    label_axes(ax[1], None, "crank torque [N·m]", legend=10, grid=None)
    for n, c in (("coupler_mid_strain", "C0"), ("rocker_mid_strain", "C1")):
        ax[2].plot(by_cs["angle_deg"], by_cs[n] * 1e6, color=c, label=f"{n.split('_')[0]}, co-simulation")
        ax[2].plot(by_c["angle_deg"], by_c[n] * 1e6, "--", color=c, label=f"{n.split('_')[0]}, constant speed")
    label_axes(ax[2], "crank angle [deg]", "mid surface strain [µε]", legend=8, grid=None)
    files.append(save_figure(fig, out_dir / "cosim_runup_angle.png", show))
    return files


def ssp_masters_figure(path, ours, lc, label="", show=False):
    """Our master against libcosim on the .ssp: speed, strains and the relative difference; PNG path."""
    fig, axes = new_figure(3, 1, figsize=(8, 8), show=show, sharex=True)
    axes = axes[:, 0]
    a = ours[1:]
    n = min(a.shape[0], lc.shape[0])
    a, b = a[:n], lc[:n]
    rpm = 30.0 / math.pi
    axes[0].plot(a["time"], a["motor.speed"] * rpm, label="our master (Jacobi)")
    axes[0].plot(b["time"], b["motor.speed"] * rpm, "--", label="libcosim")
    axes[1].plot(a["time"], a["linkage.coupler_mid_strain"] * 1e6, label="coupler")
    axes[1].plot(a["time"], a["linkage.rocker_mid_strain"] * 1e6, label="rocker")
    for name in ("motor.speed", "linkage.crank_torque", "linkage.coupler_mid_strain"):
        scale = float(np.max(np.abs(b[name]))) or 1.0
        axes[2].semilogy(a["time"], np.abs(a[name] - b[name]) / scale + 1e-18, label=name)
    for ax, y in zip(axes, ("crank speed [rpm]", "mid surface strain [µε]",
                            "|ours − libcosim| / max|·| [1] (+1e-18)")):
        label_axes(ax, None, y, legend=10 if ax is not axes[2] else 8, grid=None)
    axes[2].set_xlabel("time [s]")
    fig.suptitle(f"LinkageDrive.ssp{' + ' + label if label else ''}: our master vs libcosim (Jacobi)")
    return save_figure(fig, path, show)
