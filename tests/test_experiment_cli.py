"""``rheodem experiment fit`` / ``overlay`` end to end on the synthetic data set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rheodem.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "experiment"
TRUTH = json.loads((EXAMPLES / "truth.json").read_text())
MODEL = TRUTH["model"]
ALL = sorted(str(p) for p in (EXAMPLES / "timesweeps").glob("*.csv"))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("fit")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["experiment", "fit", *ALL, "--solvent-viscosity", "2000 mPa·s",
                   "--flow-curve", str(EXAMPLES / "flow_curve.csv"), "--out", str(out), "--json", "--no-figures"])
    assert rc == 0
    return out, json.loads(buf.getvalue())


def test_fit_json_summary(fitted) -> None:
    out, d = fitted
    assert d == json.loads((out / "fit.json").read_text())
    assert abs(d["slope"] - MODEL["SLOPE"]) < 2 * d["slope_err"]
    assert d["slope_ci95"][0] < MODEL["SLOPE"] < d["slope_ci95"][1]
    assert d["n_tests"] == 27 and d["n_fit"] == 21
    assert d["solvent_viscosity"] == pytest.approx(2.0)
    assert 0.5 < d["gamma0_c"] < 1.0 and d["gamma0_c_estimated"]
    truth = {Path(t["file"]).name: t for t in TRUTH["tests"]}
    for t in d["tests"]:
        ref = truth[Path(t["source"]).name]
        assert t["gamma0"] == pytest.approx(ref["gamma0"], rel=5e-3)
        assert t["omega"] == pytest.approx(ref["omega"], rel=1e-5)
        assert abs(t["eta_star_r"] - ref["true_eta_star_r"]) < 3.5 * t["eta_star_r_err"]
        assert t["in_fit"] == (ref["gamma0"] < 1.0)
    fc = d["flow_curve"]
    assert fc["flat"] and abs(fc["eta_r_mean"] - MODEL["ETA_SS"]) < 3 * fc["eta_r_err"]
    assert d["cox_merz"]["rate"] == "max" and len(d["cox_merz"]["ratios"]) == 27
    header = (out / "plateaus.csv").read_text().splitlines()[0].split(",")
    assert {"gamma0", "omega", "max_rate", "eta_star_r", "eta_star_r_err", "regime", "in_fit"} <= set(header)


def test_overlay_from_fit_json(fitted, capsys) -> None:
    out, d = fitted
    rc = main(["experiment", "overlay", str(out / "fit.json"), str(EXAMPLES / "sweep_synthetic.csv"),
               "--out", str(out), "--json", "--no-figures"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["vertical_method"] == "ss" and s["horizontal_method"] == "sr_crit"
    assert s["vertical_shift"] == pytest.approx(s["sim_ss_eta_r"] / d["flow_curve"]["eta_r_mean"])
    assert s["experiment_fit"]["slope"] == pytest.approx(d["slope"], abs=1e-9)  # shift-invariant
    assert abs(s["simulation_fit"]["slope"] - MODEL["SIM_SLOPE"]) < 3 * s["simulation_fit"]["slope_err"]
    assert s["rms_log_residual"] < 0.03
    assert (out / "overlay_points.csv").read_text().startswith("sr,eta_star_r_shifted")


def test_overlay_from_csv_needs_the_ss_level(fitted, capsys) -> None:
    out, _ = fitted
    rc = main(["experiment", "overlay", str(out / "plateaus.csv"), str(EXAMPLES / "sweep_synthetic.csv"),
               "--out", str(out / "o2"), "--no-figures"])
    assert rc == 1
    assert "--exp-eta-r" in capsys.readouterr().err
    rc = main(["experiment", "overlay", str(out / "plateaus.csv"), str(EXAMPLES / "sweep_synthetic.csv"),
               "--out", str(out / "o2"), "--no-figures", "--exp-eta-r", "8", "--horizontal", "fit"])
    assert rc == 0
    s = json.loads((out / "o2" / "overlay.json").read_text())
    assert s["horizontal_method"] == "fit" and s["vertical_method"] == "ss"


def test_fit_writes_figures(tmp_path: Path, capsys) -> None:
    few = [str(EXAMPLES / "timesweeps" / f"timesweep_g{g}pct_w{w}.csv") for g in (0.5, 5) for w in (5, 50, 200)]
    rc = main(["experiment", "fit", *few, "--solvent-viscosity", "2", "--flow-curve",
               str(EXAMPLES / "flow_curve.csv"), "--gamma0-c", "1", "--out", str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "slope = " in text and "6 tests, 6 in the master-curve fit" in text
    for name in ("time_sweeps.png", "master_curve.png", "cox_merz.png", "fit.json", "plateaus.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "time_sweeps.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc = main(["experiment", "overlay", str(tmp_path / "fit.json"), str(EXAMPLES / "sweep_synthetic.csv"),
               "--out", str(tmp_path)])
    assert rc == 0 and (tmp_path / "overlay.png").stat().st_size > 0


def test_fit_with_instrument_column_map(tmp_path: Path, capsys) -> None:
    # the TRIOS-like export is read with the preset map (it fails later, for want of tests)
    files = [str(EXAMPLES / "instrument" / "trios_timesweep_g1pct_w50.txt")]
    rc = main(["experiment", "fit", *files, "--solvent-viscosity", "2", "--column-map", "trios",
               "--out", str(tmp_path), "--no-figures", "--gamma0-c", "1"])
    assert rc == 1  # a single test cannot make a master curve
    assert "only 1" in capsys.readouterr().err


def test_bad_file_is_reported_with_file_row_column(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.csv"
    good = (EXAMPLES / "timesweeps" / "timesweep_g1pct_w5.csv").read_text().splitlines()
    cells = good[5].split(",")  # line 6 of the file (comment, header, 4 data rows before it)
    good[5] = ",".join(cells[:4] + ["twelve"])
    bad.write_text("\n".join(good) + "\n")
    rc = main(["experiment", "fit", *ALL[:3], str(bad), "--solvent-viscosity", "2", "--out", str(tmp_path)])
    assert rc == 1
    err = capsys.readouterr().err
    assert f"{bad}, row 6, column 'loss_modulus [Pa]': non-numeric value 'twelve'" in err
    rc = main(["experiment", "fit", *ALL[:3], "--solvent-viscosity", "-1", "--out", str(tmp_path)])
    assert rc == 1 and "positive" in capsys.readouterr().err
    rc = main(["experiment", "fit", str(tmp_path / "missing.csv"), "--solvent-viscosity", "1",
               "--out", str(tmp_path)])
    assert rc == 1 and "missing.csv" in capsys.readouterr().err


def test_experiment_without_subcommand_prints_help(capsys) -> None:
    assert main(["experiment"]) == 2
    assert "fit" in capsys.readouterr().out


def test_fit_with_extra_column_mapping(tmp_path: Path, capsys) -> None:
    # instrument-style names for strain and moduli, mapped on the command line
    files = []
    for g, w in ((0.5, 5), (5, 50), (50, 200)):
        src = (EXAMPLES / "timesweeps" / f"timesweep_g{g}pct_w{w}.csv").read_text()
        src = src.replace("strain_amplitude [%]", "Osc. strain (%)").replace("storage_modulus [Pa]", "G' (Pa)")
        p = tmp_path / f"t{g}_{w}.csv"
        p.write_text(src)
        files.append(str(p))
    args = ["experiment", "fit", *files, "--solvent-viscosity", "2", "--gamma0-c", "1",
            "--out", str(tmp_path / "o"), "--no-figures", "--json"]
    assert main(args) == 1
    assert "missing column" in capsys.readouterr().err
    assert main(args + ["--map", "Osc. strain=strain_amplitude", "--map", "G'=storage_modulus"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_fit"] == 3
    truth = {Path(t["file"]).name.replace("timesweep_g", "t").replace("pct_w", "_"): t for t in TRUTH["tests"]}
    for t in d["tests"]:
        ref = truth[Path(t["source"]).name]
        assert abs(t["eta_star_r"] - ref["true_eta_star_r"]) < 3.5 * t["eta_star_r_err"]
