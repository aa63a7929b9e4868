"""Table 1, Fig. 1, Table 2: the data, both fits (:mod:`linkdamp.damping`, on the printed "Average"
column) with residuals, the δs, Eq. (2)/(3) against the printed numbers.
"""
from __future__ import annotations

import time

import numpy as np

from .report import Result, Section, start
from .results import structured, write_csv

__all__ = ["PRINTED", "run_table1"]

#: Numbers as printed in the paper (strings keep the printed digits).
PRINTED = {
    "parabolic": {"c2": "5104.4", "c1": "-1.68", "c0": "0.00266"},
    "exponential": {"a": "0.002318", "b": "421.14"},
    "delta_parabolic": "0.00006705",
    "delta_exponential": "0.00007810",
}


def _agrees(value, literal):
    """True if value rounded to the literal's printed decimals equals the printed number."""
    return round(value, len(literal.split(".")[1]) if "." in literal else 0) == float(literal)


def _pct(measured, printed):
    return 100.0 * (measured - printed) / abs(printed)


def run_table1(out_dir="results", *, quick=False, progress=True, show_plot=False):
    """Table 1, Fig. 1 and Table 2 (quick changes nothing); numbers: ``parabolic`` and ``exponential``
    (coefficients against the printed ones, residuals, δ), ``strain``, ``row_mean``."""
    from linkdamp import damping as dmp

    from . import plots

    out_dir, t0 = start(out_dir)
    tab = dmp.load_table1()
    eps, v, mean, std = tab.strain, tab.average, tab.trial_mean, tab.trial_std
    (c2, c1, c0), delta_p = dmp.fit_parabolic(eps, v)
    (a, b), delta_e = dmp.fit_exponential(eps, v)
    par, expo = dmp.ParabolicLoss(c2, c1, c0), dmp.ExponentialLoss(a, b)
    res_p, res_e = par(eps) - v, expo(eps) - v
    res_pp, res_pe = dmp.PAPER_PARABOLIC(eps) - v, dmp.PAPER_EXPONENTIAL(eps) - v
    strain_calc = np.asarray(dmp.specimen_root_strain(tab.load))
    pr = PRINTED
    d_pp, d_pe = float(pr["delta_parabolic"]), float(pr["delta_exponential"])
    out = {}
    for law, coef, res, delta, d_pr, paper in (
            ("parabolic", {"c2": c2, "c1": c1, "c0": c0}, res_p, delta_p, d_pp, dmp.PAPER_PARABOLIC),
            ("exponential", {"a": a, "b": b}, res_e, delta_e, d_pe, dmp.PAPER_EXPONENTIAL)):
        out[law] = {**coef, "printed": {k: float(s) for k, s in pr[law].items()},
                    "agrees_to_printed_digits": {k: _agrees(val, pr[law][k]) for k, val in coef.items()},
                    "residuals": res, "delta": delta, "delta_printed": d_pr,
                    "delta_diff_percent": _pct(delta, d_pr), "delta_of_printed_equation": dmp.fit_delta(paper, eps, v)}
    iw = int(np.argmax(np.abs(mean - v)))
    out["strain"] = {"computed": strain_calc, "printed": eps,
                     "max_rel_diff": float(np.max(np.abs((strain_calc - eps) / eps)))}
    out["row_mean"] = {"trial_mean": mean, "printed_average": v, "trial_std": std,
                       "max_abs_diff": float(np.max(np.abs(mean - v))), "worst_row_load": float(tab.load[iw])}

    rows = structured({
        "load": tab.load, "strain_printed": eps, "strain_computed": strain_calc,
        **{f"trial{i + 1}": tab.trials[:, i] for i in range(5)},
        "average_printed": v, "trial_mean": mean, "trial_std": std,
        "parabolic_fit": par(eps), "parabolic_residual": res_p,
        "exponential_fit": expo(eps), "exponential_residual": res_e,
        "eq2_printed_residual": res_pp, "eq3_printed_residual": res_pe,
    }, first="load")
    f_data = write_csv(out_dir / "table1_fits.csv", rows)
    coef = structured({
        "coefficient": np.array(["c2", "c1", "c0", "a", "b", "delta_parabolic", "delta_exponential"]),
        "fitted": np.array([c2, c1, c0, a, b, delta_p, delta_e]),
        "printed": np.array([float(x) for law in ("parabolic", "exponential") for x in pr[law].values()]
                            + [d_pp, d_pe]),
    }, first="coefficient")
    f_coef = write_csv(out_dir / "table1_coefficients.csv", coef)
    e_plot = np.linspace(0.15e-3, 0.39e-3, 200)
    png = plots.table1_figure(
        out_dir / "table1_fig1.png", eps, v, std,
        {f"parabolic fit ({c2:.1f} ε² {c1:+.3f} ε {c0:+.5f})": (e_plot, par(e_plot)),
         f"exponential fit ({a:.6f} exp({b:.2f} ε))": (e_plot, expo(e_plot))},
        {"parabolic": res_p, "exponential": res_e}, show=show_plot)

    sec = Section("Table 1, Fig. 1, Table 2: loss factor against strain amplitude")
    sec.text("Data: Table 1 as shipped in `linkdamp/data/table1.csv` (loss factors in percent in the "
             "paper, fractions here). Fitted data: the printed *Average* column, as the paper did. "
             "Eq. (2): ordinary least squares of a parabola; Eq. (3): nonlinear least squares of "
             "a·exp(bε) on v itself. δ = sqrt(Σ rᵢ²) (Table 2).")
    sec.table(["load [N]", "trials 1–5 [%]", "printed average [%]", "mean of trials [%]",
               "trial std [%]", "strain printed [1e-3]", "strain P·L·(h/2)/(E·I) [1e-3]"],
              [[f"{tab.load[i]:.1f}", " ".join(f"{x * 100:.4f}" for x in tab.trials[i]),
                f"{v[i] * 100:.4f}", f"{mean[i] * 100:.5f}", f"{std[i] * 100:.4f}",
                f"{eps[i] * 1e3:.4f}", f"{strain_calc[i] * 1e3:.4f}"] for i in range(5)],
              "Table 1 with the trial statistics and the strain column recomputed from the loads")
    sec.text(f"The strain column follows from the loads to {out['strain']['max_rel_diff'] * 100:.3f} % "
             f"(largest relative difference). The printed average of the {tab.load[iw]:g} N row "
             f"({v[iw] * 100:.4f} %) is not the mean of its five trials ({mean[iw] * 100:.5f} %); "
             "the printed column is what is fitted.")
    sec.table(["quantity", "fitted", "printed", "difference [%]", "equal to printed digits"],
              [[f"Eq. ({2 if law == 'parabolic' else 3}) {k}", f"{out[law][k]:.6g}", s,
                f"{_pct(out[law][k], float(s)):+.4f}", str(out[law]["agrees_to_printed_digits"][k])]
               for law in ("parabolic", "exponential") for k, s in pr[law].items()]
              + [[f"Table 2 δ {law}", f"{d:.4g}", pr[f"delta_{law}"], f"{_pct(d, dp):+.2f}", str(round(d, 8) == dp)]
                 for law, d, dp in (("parabolic", delta_p, d_pp), ("exponential", delta_e, d_pe))],
              "Eq. (2), Eq. (3) and Table 2: fitted against printed")
    sec.table(["load [N]", "strain [1e-3]", "parabolic residual [%]", "exponential residual [%]",
               "Eq. (2) as printed, residual [%]", "Eq. (3) as printed, residual [%]"],
              [[f"{tab.load[i]:.1f}", f"{eps[i] * 1e3:.4f}"]
               + [f"{r[i] * 100:+.5f}" for r in (res_p, res_e, res_pp, res_pe)] for i in range(5)],
              "Residuals, fit minus printed average")
    sec.text(f"Eq. (2) is reproduced to every printed digit with δ = {delta_p:.4g} "
             f"(printed {pr['delta_parabolic']}). Eq. (3) is reproduced to its printed digits "
             f"(a = {a:.6g}, b = {b:.5g}), but its δ is {delta_e:.4g} against the printed "
             f"{d_pe:.4g} ({_pct(delta_e, d_pe):+.1f} %); the δ of the "
             f"printed, rounded Eq. (3) is {out['exponential']['delta_of_printed_equation']:.4g}. "
             "The difference is reported, not tuned away. As in the paper, the parabola fits better.")
    sec.figure(png, "Fig. 1 reproduced: Table 1 (error bars: trial standard deviation), both fits "
                    "and their residuals")
    return Result(sec, out, [f_data, f_coef, png], time.perf_counter() - t0)
