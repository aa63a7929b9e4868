"""Figures of the KED four-bar model (linkdamp.fourbar), printed as tables.

Every run starts from the quasi-static state at 200 rpm and is evaluated over the second
revolution: mid strains per height and damping model (``strains``), without the geometric
stiffness and with elastic-state axial forces (``stiffening``), under refinement (``refinement``);
the first natural frequency over a revolution (``frequency``); the wall time of 1 s (``runtime``).

Run from the repository root:  .venv/bin/python harness/fourbar_figures.py [section ...]
(sections: strains stiffening refinement frequency runtime; default all).
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from linkdamp.fourbar import DEFAULT_CRANK_SPEED, FourBarModel, FourBarParameters

__all__ = ["HEIGHTS", "MODELS", "steady_stats", "strain_table", "refinement_table", "frequency_range", "runtime",
           "main"]

HEIGHTS = (0.0015, 0.002, 0.0025)      # rocker heights of Table 4 [m]
MODELS = (0, 1)                         # linear, parabolic
REV = 2.0 * math.pi / DEFAULT_CRANK_SPEED   # one revolution at 200 rpm [s]
DT = 5e-4
KEYS = ("coupler_mid_strain", "rocker_mid_strain")


def steady_stats(params: FourBarParameters, dt: float = DT, axial_force: str = "kinetostatic") -> dict:
    """Two revolutions at 200 rpm: peak-to-peak and peak |.| of the mid strains over the second,
    passes per step, wall time [s]."""
    model = FourBarModel(params, axial_force=axial_force)
    t0 = time.perf_counter()
    run = model.simulate(2 * REV, dt, DEFAULT_CRANK_SPEED)
    wall = time.perf_counter() - t0
    sel = run["time"] >= REV - 1e-12
    out = {k: {"ptp": float(np.ptp(run[k][sel])), "peak": float(np.abs(run[k][sel]).max())} for k in KEYS}
    return out | {"passes_mean": float(run["passes"][1:].mean()), "passes_max": int(run["passes"].max()),
                  "wall": wall}


def strain_table(stiffening: bool = True, axial_force: str = "kinetostatic", models=MODELS,
                 heights=HEIGHTS, dt: float = DT) -> dict:
    """{(height, model): steady_stats} of the mid strains at 200 rpm."""
    return {(h, m): steady_stats(FourBarParameters(rocker_height=h, damping_model=m,
                                                   axial_force_stiffening=stiffening), dt, axial_force)
            for h in heights for m in models}


def refinement_table(dt: float = DT) -> dict:
    """Peak |mid strain| (second revolution) for (N, dt) = (4, dt), (8, dt), (4, dt/2) and changes [%]."""
    cases = {"N=4, dt": (4, dt), "N=8, dt": (8, dt), "N=4, dt/2": (4, dt / 2)}
    stats = {name: steady_stats(FourBarParameters(elements_per_link=n), step) for name, (n, step) in cases.items()}
    base = stats["N=4, dt"]
    change = {name: {k: 100.0 * (s[k]["peak"] / base[k]["peak"] - 1.0) for k in KEYS}
              for name, s in stats.items() if name != "N=4, dt"}
    return {"stats": stats, "change_percent": change}


def frequency_range(heights=HEIGHTS, n_angles: int = 72) -> dict:
    """{height: {"elastic": (min, max), "with_axial": (min, max), "second_elastic"}} natural frequencies [Hz]."""
    th = np.linspace(0.0, 2.0 * math.pi, n_angles, endpoint=False)
    out = {}
    for h in heights:
        model = FourBarModel(FourBarParameters(rocker_height=h))
        f_el = np.array([model.natural_frequencies(t, 1)[0] for t in th])
        f_ax = np.array([model.natural_frequencies(t, 1, DEFAULT_CRANK_SPEED, 0.0, True)[0] for t in th])
        out[h] = {"elastic": (float(f_el.min()), float(f_el.max())),
                  "with_axial": (float(f_ax.min()), float(f_ax.max())),
                  "second_elastic": float(model.natural_frequencies(0.0, 2)[1])}
    return out


def runtime(t_end: float = 1.0, dt: float = DT, elements: int = 4) -> dict:
    """Wall time [s] to simulate t_end [s] at 200 rpm (default model), passes per step, time per pass."""
    model = FourBarModel(FourBarParameters(elements_per_link=elements))
    t0 = time.perf_counter()
    run = model.simulate(t_end, dt)
    wall = time.perf_counter() - t0
    passes = run["passes"][1:]
    return {"wall": wall, "steps": int(passes.size), "passes_mean": float(passes.mean()),
            "passes_max": int(passes.max()), "ms_per_pass": 1e3 * wall / passes.sum(),
            "ms_per_step": 1e3 * wall / passes.size}


def _ue(x):
    return f"{1e6 * x:7.2f}"


def _print_strains(title, table):
    print(title + "\n  rocker h [mm] | model | coupler ptp [ue] | rocker ptp [ue] | passes/step | wall [s]")
    for (h, m), s in table.items():
        print(f"  {1e3 * h:13.1f} | {m:5d} | {_ue(s['coupler_mid_strain']['ptp']):>16} | "
              f"{_ue(s['rocker_mid_strain']['ptp']):>15} | {s['passes_mean']:5.2f} (max {s['passes_max']}) | "
              f"{s['wall']:6.1f}")


def _print_change(title, on, off):
    print(title + "\n  rocker h [mm] | model | coupler ptp change [%] | rocker ptp change [%]")
    for (h, m) in on:
        dc, dr = (100.0 * (on[(h, m)][k]["ptp"] / off[(h, m)][k]["ptp"] - 1.0) for k in KEYS)
        print(f"  {1e3 * h:13.1f} | {m:5d} | {dc:+22.2f} | {dr:+21.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sections", nargs="*",
                    default=["strains", "stiffening", "refinement", "frequency", "runtime"])
    sections = ap.parse_args(argv).sections
    if "strains" in sections or "stiffening" in sections:
        base = strain_table()
        _print_strains("Steady 200 rpm, peak-to-peak mid strains (stiffening on, kinetostatic axial force):", base)
    if "stiffening" in sections:
        off = strain_table(stiffening=False)
        _print_strains("\nSame, axial_force_stiffening off (classic KED):", off)
        _print_change("\nEffect of the stiffening (on vs off):", base, off)
        elastic = strain_table(axial_force="elastic")
        _print_strains("\nSame, stiffening with elastic-state axial forces (axial_force='elastic'):", elastic)
        _print_change("\nElastic vs kinetostatic axial force:", elastic, base)
    if "refinement" in sections:
        ref = refinement_table()
        print("\nRefinement, peak |mid strain| over the second revolution (default model, 200 rpm):")
        for name, s in ref["stats"].items():
            print(f"  {name:10s}: coupler {_ue(s['coupler_mid_strain']['peak'])} ue, rocker "
                  f"{_ue(s['rocker_mid_strain']['peak'])} ue, passes/step {s['passes_mean']:.2f}, "
                  f"wall {s['wall']:.1f} s")
        for name, c in ref["change_percent"].items():
            print(f"  change {name:10s}: coupler {c['coupler_mid_strain']:+.4f} %, rocker "
                  f"{c['rocker_mid_strain']:+.4f} %")
    if "frequency" in sections:
        print("\nFirst natural frequency of the mechanism over a revolution [Hz] (min / max):")
        for h, f in frequency_range().items():
            print(f"  rocker {1e3 * h:.1f} mm: elastic K (omega of Eq. (9)) {f['elastic'][0]:.4f} / "
                  f"{f['elastic'][1]:.4f}; with K_G at 200 rpm {f['with_axial'][0]:.2f} / "
                  f"{f['with_axial'][1]:.2f}; 2nd elastic {f['second_elastic']:.2f}")
    if "runtime" in sections:
        r = runtime()
        print(f"\nRuntime: 1 s at 200 rpm, dt = 5e-4 s, N = 4: wall {r['wall']:.2f} s, {r['steps']} steps, "
              f"passes/step {r['passes_mean']:.2f} (max {r['passes_max']}), {r['ms_per_step']:.2f} ms/step, "
              f"{r['ms_per_pass']:.2f} ms/pass (incl. outputs)")


if __name__ == "__main__":
    main()
