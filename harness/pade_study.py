"""Table 3: Padé degree q against its δ bound, and the error of ``expm_pade(delta=pade_bound(q))``
against ``scipy.linalg.expm`` on the four-bar's own step matrices (F·dt of Eq. (12), Van Loan of Eq. (14)).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .report import Result, Section, start
from .results import structured, write_csv

__all__ = ["TABLE3_PRINTED", "DEFAULT_INTERNAL_STEP", "step_matrices", "run_pade"]

TABLE3_PRINTED = {1: 1e-1, 2: 1e-4, 3: 1e-6, 4: 1e-9, 5: 1e-13, 6: 1e-16, 7: 1e-19, 8: 1e-23}

DEFAULT_INTERNAL_STEP = 1e-4  # [s], when ElasticLinkage.fmu is not built to read it from


def _linkage_internal_step(fmu_dir=None):
    """(internal_step [s], source) of the built ElasticLinkage FMU, or the fallback."""
    from .fmi import Archive, fmu_path
    try:
        v = Archive.load(fmu_path("ElasticLinkage", fmu_dir)).start_values()["internal_step"]
        if v:
            return float(v), "ElasticLinkage.fmu modelDescription"
    except (FileNotFoundError, KeyError):
        pass
    return DEFAULT_INTERNAL_STEP, "fallback (FMU not built)"


def step_matrices(crank_angles_deg=(0.0, 90.0, 180.0, 270.0), dts=(1e-4,), rocker_height=0.002,
                  damping_model=1, crank_speed=200.0 * math.pi / 30.0):
    """The four-bar's step matrices: list of dicts (kind, crank_angle_deg, dt, A); kind "F dt":
    A = F dt, or "augmented": the Van Loan matrix [[F dt, g dt], [0, 0]]. Crank speed [rad/s]."""
    from linkdamp.fourbar import FourBarModel, FourBarParameters
    from linkdamp.integrator import first_order
    from linkdamp.kinematics import CrankMotion

    model = FourBarModel(FourBarParameters(rocker_height=rocker_height, damping_model=damping_model))
    motion = CrankMotion(0.0, 0.0, crank_speed, 0.0)
    n = model.n_dof
    out = []
    for deg in crank_angles_deg:
        t = math.radians(deg) / crank_speed
        z = model.quasi_static_state(t, motion)
        F, g = first_order(*model.matrices(t, z[:n], z[n:], motion))
        for dt in dts:
            out.append({"kind": "F dt", "crank_angle_deg": float(deg), "dt": float(dt), "A": F * dt})
            aug = np.zeros((2 * n + 1, 2 * n + 1))
            aug[:2 * n, :2 * n] = F * dt
            aug[:2 * n, 2 * n] = g * dt
            out.append({"kind": "augmented", "crank_angle_deg": float(deg), "dt": float(dt), "A": aug})
    return out


def run_pade(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
             crank_angles=None, dts=None, q_values=range(1, 9), rocker_height=0.002, internal_step=None):
    """Table 3 and the measured Padé error (options: ``pade --help``); numbers: ``q``, ``bound``,
    ``printed``, ``max_error`` (per q, over all matrices) and its breakdowns, ``error_at_default_delta``."""
    import scipy.linalg
    from linkdamp.pade import expm_pade, pade_bound, pade_order

    from . import plots

    out_dir, t0 = start(out_dir)
    crank_angles = ((0.0, 180.0) if quick else (0.0, 90.0, 180.0, 270.0)) if crank_angles is None else crank_angles
    internal_step, src = _linkage_internal_step(fmu_dir) if internal_step is None else (internal_step, "given")
    dts = sorted({float(internal_step), 1e-5, 1e-4, 1e-3}) if dts is None else dts
    qs = [int(q) for q in q_values]
    mats = step_matrices(crank_angles, dts, rocker_height)
    variants = ("as implemented", "balanced")
    rows = {k: [] for k in ("variant", "kind", "crank_angle_deg", "dt", "norm_inf", "q", "j", "rel_error")}
    err = {v: np.zeros((len(mats), len(qs))) for v in variants}
    err_def = 0.0  # at the default delta = 1e-16
    for i, m in enumerate(mats):
        A, ref = m["A"], scipy.linalg.expm(m["A"])
        nref = np.linalg.norm(ref, 1)
        err_def = max(err_def, np.linalg.norm(expm_pade(A, 1e-16) - ref, 1) / nref)
        # Diagonal balancing (not in the paper): B = D^-1 A D with D = diag(s), s powers of two.
        B, (s, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        for k, q in enumerate(qs):
            delta = min(pade_bound(q) * (1.0 + 1e-12), 0.999)
            for var, X in zip(variants, (A, B)):
                E, info = expm_pade(X, delta=delta, return_info=True)
                if info["q"] != q:
                    raise RuntimeError(f"delta = {delta!r} selected q = {info['q']}, expected {q}")
                if var == "balanced":
                    E = s[:, None] * E / s[None, :]
                err[var][i, k] = np.linalg.norm(E - ref, 1) / nref
                for key, val in zip(rows, (var, m["kind"], m["crank_angle_deg"], m["dt"],
                                           np.linalg.norm(X, np.inf), q, info["j"], err[var][i, k])):
                    rows[key].append(val)
    bound = np.array([pade_bound(q) for q in qs])
    printed = np.array([TABLE3_PRINTED.get(q, np.nan) for q in qs])
    magnitude = 10.0 ** np.floor(np.log10(bound))
    kinds = sorted({m["kind"] for m in mats})
    raw, bal = err["as implemented"], err["balanced"]
    by_kind = {kd: raw[[m["kind"] == kd for m in mats]].max(axis=0) for kd in kinds}
    by_dt, by_dt_bal = ({dt: e[[m["dt"] == dt for m in mats]].max(axis=0) for dt in dts} for e in (raw, bal))
    max_err, max_bal = raw.max(axis=0), bal.max(axis=0)
    q_def = pade_order(1e-16)
    js = np.array(rows["j"]).reshape(len(mats), len(qs), len(variants))[:, 0, :]
    norms = np.array([np.linalg.norm(m["A"], np.inf) for m in mats])
    rho = np.array([np.max(np.abs(np.linalg.eigvals(m["A"]))) for m in mats])

    out = {
        "q": np.array(qs), "bound": bound, "printed": printed,
        "bound_matches_printed_magnitude": np.isclose(magnitude, printed, rtol=1e-9),
        "max_error": max_err, "max_error_balanced": max_bal, "max_error_by_kind": by_kind,
        "max_error_by_dt": by_dt, "max_error_balanced_by_dt": by_dt_bal,
        "q_of_delta_1e-16": q_def, "error_at_default_delta": err_def,
        "squarings": (int(js[:, 0].min()), int(js[:, 0].max())),
        "squarings_balanced": (int(js[:, 1].min()), int(js[:, 1].max())),
        "internal_step": float(internal_step), "internal_step_source": src,
        "n_matrices": len(mats), "norms": (float(norms.min()), float(norms.max())),
        "spectral_radius": (float(rho.min()), float(rho.max())),
        "dts": list(dts), "crank_angles_deg": list(crank_angles),
    }

    tab3 = structured({"q": np.array(qs), "bound": bound, "printed_delta": printed,
                       "max_rel_error": max_err, "max_rel_error_balanced": max_bal,
                       **{f"max_rel_error_dt_{dt:g}": v for dt, v in by_dt.items()},
                       **{f"max_rel_error_balanced_dt_{dt:g}": v for dt, v in by_dt_bal.items()}},
                      first="q")
    f_t3 = write_csv(out_dir / "pade_table3.csv", tab3)
    f_all = write_csv(out_dir / "pade_errors.csv", structured({k: np.array(v) for k, v in rows.items()},
                                                               first="variant"))
    labels = {f"as implemented, dt = {dt:g} s": v for dt, v in by_dt.items()}
    labels.update({f"balanced first, dt = {dt:g} s": v for dt, v in by_dt_bal.items()})
    png = plots.pade_figure(out_dir / "pade_table3.png", np.array(qs), bound, printed, labels, show=show_plot)

    sec = Section("Table 3: Padé degree, error bound and measured error")
    sec.text(f"Matrices: the four-bar's own step matrices (rocker {rocker_height * 1e3:g} mm, parabolic "
             f"damping, 200 rpm, quasi-static state at crank angles "
             f"{', '.join(f'{a:g}' for a in crank_angles)} deg): F·dt and the augmented Van Loan matrix "
             f"[[F·dt, g·dt], [0, 0]] of Eq. (14), for dt = {', '.join(f'{d:g}' for d in dts)} s (the "
             f"FMU's internal_step = {internal_step:g} s, {src}); {len(mats)} matrices. Error: "
             "‖expm_pade − scipy.linalg.expm‖₁ / ‖scipy.linalg.expm‖₁, delta = bound(q), which "
             "selects exactly that q. *As implemented*: the paper's algorithm on the matrix itself; "
             "*balanced*: the same call on D⁻¹AD (scipy.linalg.matrix_balance, D a diagonal of "
             "powers of two, exact), transformed back — not in the paper, shown to explain the error.")
    sec.table(["q", "bound(q)", "Table 3 δ", "10^floor(log10 bound) = printed",
               "max error, as implemented", "max error, balanced"],
              [[str(q), f"{bound[k]:.3g}", f"{printed[k]:.0e}",
                str(bool(out['bound_matches_printed_magnitude'][k])), f"{max_err[k]:.2e}",
                f"{max_bal[k]:.2e}"] for k, q in enumerate(qs)],
              "Table 3 against the bound, and the error measured on the four-bar's step matrices")
    sec.table(["dt [s]", *[f"q = {q}" for q in qs]],
              [[f"{dt:g}", *[f"{by_dt[dt][k]:.1e} / {by_dt_bal[dt][k]:.1e}" for k in range(len(qs))]]
               for dt in dts], "Max error per dt: as implemented / balanced")
    ok = bool(np.all(out["bound_matches_printed_magnitude"]))
    i4 = qs.index(4) if 4 in qs else None
    sec.text(
        f"Table 3's δ is the bound to its order of magnitude ({'every' if ok else 'not every'} row: "
        f"10^floor(log10 bound(q)) equals the printed δ), so requesting a printed δ selects q + 1 "
        f"(δ = 1e-16 gives q = {q_def}).\n\n"
        f"Measured, as implemented: the error does not fall with q; it sits at "
        f"{max_err.min():.1e}–{max_err.max():.1e} for every q, and at the default δ = 1e-16 it is "
        f"{err_def:.2e} (≤ 1e-12 {'holds' if err_def <= 1e-12 else 'is NOT reached'}). Why: "
        f"‖F·dt‖∞ = {norms.min():.2g}…{norms.max():.2g} is set by the stiff axial terms of M⁻¹K in "
        f"the displacement–acceleration block (units m → m/s²), far above the spectral radius "
        f"{rho.min():.2g}…{rho.max():.2g}; step 1 then takes j = {out['squarings'][0]}…"
        f"{out['squarings'][1]} squarings, and rounding, amplified by each squaring, dominates the "
        f"truncation error of even q = 1.\n\n"
        f"Balanced first, the same algorithm needs j = {out['squarings_balanced'][0]}…"
        f"{out['squarings_balanced'][1]}, the error falls with q as the bound says "
        f"(q = 1: {max_bal[0]:.1e}" + (f", q = 4: {max_bal[i4]:.1e}" if i4 is not None else "") +
        f") down to a floor of {max_bal[-1]:.1e} at q = {qs[-1]}"
        + (f"; at q = {q_def} it is {max_bal[qs.index(q_def)]:.1e}" if q_def in qs else "") + ".")
    sec.figure(png, "Measured relative error of expm_pade against q, with the bound and Table 3")
    if progress:
        print(f"[pade] {len(mats)} matrices x {len(qs)} q in {time.perf_counter() - t0:.1f} s", flush=True)
    return Result(sec, out, [f_t3, f_all, png], time.perf_counter() - t0)
