"""The harness: every worked example of the CLI help runs, and each scenario is checked on its numbers.

The examples run in this process through the session fixture ``cli_example``
(tests/conftest.py), on the FMUs that the ``fmu_dir`` fixture builds.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

from harness.fmi import Archive, FmuMissingError
from harness.master import simulate
from harness.results import structured, write_csv

ROOT = Path(__file__).resolve().parents[1]


def help_examples():
    """Every example line that ``python -m harness <subcommand> --help`` prints."""
    from harness.__main__ import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return [line.strip() for p in sub.choices.values() for line in (p.epilog or "").splitlines()
            if line.strip().startswith("python -m harness")]


# ------------------------------------------------------------------ results

def test_csv_time_first_and_round_trip(tmp_path):
    res = structured({"root_strain": np.array([1e-4, -2.5e-5]), "time": np.array([0.0, 1e-3])})
    assert res.dtype.names == ("time", "root_strain")
    path = write_csv(tmp_path / "r.csv", res)
    assert path.read_text().splitlines()[0] == '"time","root_strain"'  # fmpy's CSV format
    back = read_csv(path)
    assert back.dtype.names == ("time", "root_strain")
    np.testing.assert_array_equal(back["root_strain"], res["root_strain"])  # round-trip exact


def test_missing_fmu_says_how_to_build(tmp_path):
    with pytest.raises(FmuMissingError, match=r"build the FMUs first: python build/build\.py"):
        simulate("DampedCantilever", 0.1, 1e-3, fmu_dir=tmp_path)


# ------------------------------------------------------------------- FMU driver

def test_values_by_name_round_trip_and_a_wrong_type_is_refused_before_the_call(fmu_dir):
    """Real, Integer and Boolean set by name read back as set; text for a Real, 1.5 or True for an
    Integer are refused by the driver (FmiError naming the variable, no FMI call, status None)."""
    from harness.fmi import FmiError, Instance

    with Instance(fmu_dir / "ElasticLinkage.fmu", "values") as inst:
        inst.setup(0.0)
        inst.enter_initialization()
        inst.set(rocker_height=0.0025, damping_model=2, axial_force_stiffening=False)
        assert inst.get("rocker_height", "damping_model", "axial_force_stiffening") == [0.0025, 2, False]
        for name, value, what in (("rocker_height", "thick", "not a number"), ("damping_model", 1.5,
                                  "not an integer"), ("damping_model", True, "not an integer")):
            with pytest.raises(FmiError, match=f"setting {name} = {value!r}: {what}") as err:
                inst.set(**{name: value})
            assert err.value.status is None
        assert inst.get("damping_model") == 2


def test_each_instance_gets_its_own_log_messages(fmu_dir):
    """Two instances open at once: the error message of one reaches that instance only (fmpy's
    addLoggerProxy keeps one logger per process; harness.fmi passes callbacks per instance)."""
    from harness.fmi import Instance

    with Instance(fmu_dir / "DcMotor.fmu", "good", logging_on=True, strict=False) as good, \
            Instance(fmu_dir / "DcMotor.fmu", "bad", logging_on=True, strict=False) as bad:
        assert good.initialize() == 0
        assert bad.initialize(resistance=-1.0) == 3
        assert any("resistance" in text for text in bad.errors())
        assert good.errors() == [] and not any("resistance" in m[2] for m in good.messages)


def test_state_rollback_repeats_a_step_bit_for_bit(fmu_dir):
    """get_state before a step, set_state after it: the repeated step gives the same outputs;
    a serialized state continues identically in a fresh instance."""
    from harness.fmi import Instance

    with Instance(fmu_dir / "DcMotor.fmu", "a") as a, Instance(fmu_dir / "DcMotor.fmu", "b") as b:
        a.initialize(voltage=12.0)
        a.step(0.0, 1e-3)
        saved = a.get_state()
        a.step(1e-3, 1e-3)
        first = a.get("speed", "current")
        a.set_state(saved)
        a.step(1e-3, 1e-3)
        assert a.get("speed", "current") == first and first[0] > 0.0
        b.initialize()
        copy = b.deserialize_state(a.serialize_state(saved))
        b.set_state(copy)
        b.step(1e-3, 1e-3)
        assert b.get("speed", "current") == first
        a.free_state(saved)
        b.free_state(copy)


# ------------------------------------------------------------------- Table 1

def test_table1_fits_equal_printed_coefficients(cli_example):
    tmp_path, result = cli_example("python -m harness table1 --out results")
    r = result.numbers
    p, e = r["parabolic"], r["exponential"]
    assert (round(p["c2"], 1), round(p["c1"], 2), round(p["c0"], 5)) == (5104.4, -1.68, 0.00266)
    assert (round(e["a"], 6), round(e["b"], 2)) == (0.002318, 421.14)
    assert all(p["agrees_to_printed_digits"].values()) and all(e["agrees_to_printed_digits"].values())
    assert p["delta"] == pytest.approx(6.705e-5, rel=1e-4)           # Table 2, every printed digit
    assert e["delta"] == pytest.approx(7.670e-5, rel=1e-3)           # measured ...
    assert e["delta_diff_percent"] == pytest.approx(-1.79, abs=0.02)  # ... against the printed 7.81e-5
    np.testing.assert_allclose(p["residuals"].sum(), 0.0, atol=1e-12)  # OLS with an intercept
    assert r["strain"]["max_rel_diff"] < 5e-4                        # strain column to 4 digits
    assert r["row_mean"]["worst_row_load"] == 1.4                    # 0.2611 printed, 0.26172 mean
    header = read_csv(tmp_path / "table1_fits.csv").dtype.names
    assert header[0] == "load" and "parabolic_residual" in header
    md = (tmp_path / "table1_report.md").read_text()
    assert "5104.4" in md and "0.00007810" in md and "table1_fig1.png" in md


# --------------------------------------------------------------------- Padé

def test_pade_error_on_fourbar_matrices(cli_example):
    from linkdamp.pade import pade_order

    tmp_path, result = cli_example("python -m harness pade --out results --crank-angles 0 180 --dts 1e-5 1e-4 "
                                   "--internal-step 1e-4")
    r = result.numbers
    q = list(r["q"])
    assert q == list(range(1, 9)) and np.all(r["bound_matches_printed_magnitude"])
    assert r["q_of_delta_1e-16"] == pade_order(1e-16) == 7
    bal = r["max_error_balanced"]
    # truncation dominated: the error falls with q as the bound does ...
    assert np.all(np.diff(bal[:4]) < 0) and bal[0] > 1e-6
    # ... down to rounding, <= 1e-12 from the q that delta = 1e-16 selects
    assert np.all(bal[q.index(7):] <= 1e-12)
    # As implemented (no balancing, as in the paper): ||F dt||_inf >> spectral radius forces
    # 20+ squarings and the rounding floor is 1e-10 .. 1e-9 at these dt (documented in the report).
    assert r["squarings"][1] >= r["squarings_balanced"][1]
    assert r["error_at_default_delta"] <= 1e-8
    assert np.all(r["max_error"] <= 1e-8)
    t3 = read_csv(tmp_path / "pade_table3.csv")
    assert t3.dtype.names[0] == "q" and t3["printed_delta"][3] == 1e-9
    assert "| 4 | 1.23e-09 | 1e-09 |" in (tmp_path / "pade_report.md").read_text()


# --------------------------------------------------------------- cantilever

@pytest.fixture(scope="module")
def cantilever_short(cli_example):
    """The quick form: P = 0.8 N released for 0.3 s, models 0 1 2, parabolic re-identified."""
    out, result = cli_example("python -m harness cantilever --out results --quick")
    return out, result.numbers


def test_cantilever_envelope_ordering(cantilever_short):
    from linkdamp.damping import DEFAULT_LINEAR_LOSS, PAPER_EXPONENTIAL, PAPER_PARABOLIC, effective_loss_factor

    _, r = cantilever_short
    o = r["ordering"][0.8]
    a = np.mean(list(r["fig3"][0.8][k]["envelope_ref"] for k in o["envelopes"]))
    eta = {"linear": DEFAULT_LINEAR_LOSS,
           "parabolic, amplitude reading": effective_loss_factor(PAPER_PARABOLIC, a, "amplitude"),
           "exponential, amplitude reading": effective_loss_factor(PAPER_EXPONENTIAL, a, "amplitude")}
    # at 0.2e-3 root strain: eta linear 0.00260 > parabolic 0.00253 > exponential 0.00246
    implied = sorted(eta, key=eta.get, reverse=True)   # the most damped has the lowest envelope
    assert o["measured"] == implied == o["predicted"]
    assert o["agrees"]
    for lab, v in r["fig3"][0.8].items():  # envelopes match the first-mode prediction
        assert v["envelope_end"] == pytest.approx(v["predicted_envelope_end"], rel=2e-3), lab
        assert v["f1"] == pytest.approx(96.64, rel=2e-3)


def test_cantilever_reidentified_loss_factor(cantilever_short):
    from linkdamp.damping import PAPER_PARABOLIC, effective_loss_factor

    out, r = cantilever_short
    ident = r["identification"]["parabolic, amplitude reading"]
    t, amp, eta = ident["decrement_time"], ident["decrement_amplitude"], ident["decrement_eta"]
    pred = effective_loss_factor(PAPER_PARABOLIC, amp, "amplitude")
    late = t > 0.1  # the higher modes released with the beam have decayed
    assert late.sum() > 20
    rel = eta[late] / pred[late] - 1
    assert np.max(np.abs(rel)) < 0.03 and abs(np.median(rel)) < 0.01
    assert 0.0024 < np.median(eta[late]) < 0.0027
    csv = read_csv(out / "cantilever_P0.8_linear.csv")
    assert csv.dtype.names[:2] == ("time", "root_strain")
    assert csv["time"][1] == pytest.approx(2.5e-4)


# ----------------------------------------------------------------- four-bar

def test_fourbar_short_periodic_and_consistent_with_physics(fmu_dir, cli_example):
    from harness.fourbar import revolution
    from linkdamp.fourbar import FourBarModel, FourBarParameters, OUTPUT_NAMES

    tmp_path, result = cli_example("python -m harness fourbar --out results --quick")  # h = 2 mm, 2 revolutions
    r = result.numbers
    nl, lin = r["cases"][(0.002, 1)], r["cases"][(0.002, 0)]
    for link in ("coupler", "rocker"):
        assert nl["periodicity"][link] < 0.01
        assert 1e-6 < nl["p2p"][link] < 1e-3
    # the physics core, same speed and communication grid, no FMI
    step = Archive.load(fmu_dir / "ElasticLinkage.fmu").start_values()["internal_step"]
    dt = min(1e-3, step) if step else 1e-3
    model = FourBarModel(FourBarParameters(rocker_height=0.002, damping_model=1))
    phys = model.simulate(0.6, dt)
    rev = revolution(structured({"time": phys["time"], **{k: phys[k] for k in OUTPUT_NAMES}}))
    for link in ("coupler", "rocker"):
        v = np.concatenate((rev[f"raw_{link}_mid_strain"], rev[f"{link}_mid_strain"][[0, -1]]))
        assert nl["p2p"][link] == pytest.approx(v.max() - v.min(), rel=0.01), link
    # linear vs nonlinear at these strain amplitudes: a tiny difference (see the report)
    d = r["differences"][0.002]
    assert abs(d["coupler"]["percent"]) < 0.1 and abs(d["rocker"]["percent"]) < 0.1
    assert lin["p2p"]["rocker"] == pytest.approx(nl["p2p"]["rocker"], rel=1e-3)
    md = (tmp_path / "fourbar_report.md").read_text()
    assert "Peak-to-peak" in md and "fourbar_fig5_h2mm.png" in md


# --------------------------------------------------------------- report, CLI

def test_reproduce_writes_report_with_tables(cli_example):
    tmp_path, r = cli_example("python -m harness reproduce --quick --out quick --parts table1 pade")
    assert not r.numbers["failed"] and set(r.numbers["timings"]) == {"table1", "pade"}
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    assert "| Eq. (2) c2 | 5104.44 | 5104.4 |" in md
    assert "| 4 | 1.23e-09 | 1e-09 |" in md
    assert "Run summary" in md and md.count("![") >= 2
    assert html.count("data:image/png;base64,") >= 2 and "<td>5104.4</td>" in html
    assert str(ROOT) not in md and str(ROOT) not in html


def test_a_failing_scenario_is_reported_and_fails_the_command(tmp_path, monkeypatch, capsys):
    """reproduce writes the report with the failure named in it, and exits with status 1."""
    import harness.table1
    from harness.__main__ import main

    def broken(out_dir, **kw):
        raise RuntimeError("broken on purpose")

    monkeypatch.setattr(harness.table1, "run_table1", broken)
    assert main(["reproduce", "--out", str(tmp_path), "--quiet", "--parts", "table1"]) == 1
    assert "table1: RuntimeError: broken on purpose" in capsys.readouterr().err
    assert "failed: RuntimeError: broken on purpose" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize("example", help_examples())
def test_every_example_of_the_cli_help_runs(example, cli_example):
    """Each worked example runs and writes its report; the scenario checks above read the numbers."""
    out, result = cli_example(example)
    assert result.files and all(Path(f).is_file() for f in result.files)
    assert any(Path(f).suffix == ".md" for f in result.files)
    assert not result.numbers.get("failed")


@pytest.mark.parametrize("sub", ["reproduce", "table1", "pade", "cantilever", "fourbar", "cosim", "ssp"])
def test_cli_help(sub):
    run = subprocess.run([sys.executable, "-m", "harness", sub, "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "example" in run.stdout and f"python -m harness {sub}" in run.stdout
