"""Readers, units and column maps of rheodem.experiment, and their error messages."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rheodem.experiment.readers import (
    ExperimentFileError,
    InstrumentFormat,
    read_flow_curve,
    read_time_sweep,
)
from rheodem.experiment.units import UnknownUnitError, normalise_unit, to_si

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "experiment"
CANON = "time [s],angular_frequency [rad/s],strain_amplitude [%],storage_modulus [Pa],loss_modulus [Pa]"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ------------------------------------------------------------------ units
@pytest.mark.parametrize(
    "value,unit,kind,expected",
    [
        (50.0, "%", "strain", 0.5),
        (0.5, "-", "strain", 0.5),
        (1.0, "Hz", "angular_frequency", 2 * math.pi),
        (3.0, "rad/s", "angular_frequency", 3.0),
        (1500.0, "mPa·s", "viscosity", 1.5),
        (1500.0, "mPa s", "viscosity", 1.5),
        (2.0, "Pa.s", "viscosity", 2.0),
        (2.0, "Pas", "viscosity", 2.0),
        (120.0, "cP", "viscosity", 0.12),
        (1.2, "kPa", "stress", 1200.0),
        (10.0, "dyn/cm²", "stress", 1.0),
        (2.0, "min", "time", 120.0),
        (6.0, "1/min", "shear_rate", 0.1),
        (6.0, "s⁻¹", "shear_rate", 6.0),
        (6.0, "[s-1]", "shear_rate", 6.0),
    ],
)
def test_unit_conversion(value: float, unit: str, kind: str, expected: float) -> None:
    assert to_si([value], unit, kind)[0] == pytest.approx(expected, rel=1e-12)


def test_unit_symbols_are_case_sensitive_and_unknown_units_rejected() -> None:
    assert to_si([1.0], "MPa", "stress")[0] == 1e6
    assert to_si([1.0], "mPa", "stress")[0] == 1e-3
    with pytest.raises(UnknownUnitError, match="unknown unit 'furlong' for strain; known: %"):
        to_si([1.0], "furlong", "strain")
    with pytest.raises(UnknownUnitError):
        to_si([1.0], "", "strain")  # % or fraction must be stated
    assert normalise_unit("(Pa · s)") == "Pa.s"


# ------------------------------------------------------------- canonical
def test_canonical_file_values_in_si(tmp_path: Path) -> None:
    p = write(tmp_path, "a.csv", CANON + "\n1,10,2,3,40\n2,10,2,3.5,41\n")
    s = read_time_sweep(p)
    np.testing.assert_allclose(s.time, [1, 2])
    np.testing.assert_allclose(s.omega, [10, 10])
    np.testing.assert_allclose(s.gamma0, [0.02, 0.02])
    np.testing.assert_allclose(s.eta_prime, [4.0, 4.1])  # G''/omega
    np.testing.assert_allclose(s.eta_double_prime, [0.3, 0.35])  # G'/omega
    np.testing.assert_allclose(s.storage_modulus, [3, 3.5])
    assert s.max_rate == pytest.approx(0.2)
    # gamma_tot = 4 gamma0 n_cyc = (2/pi) gamma0 omega t
    np.testing.assert_allclose(s.gamma_tot, 2 / math.pi * 0.02 * 10 * np.array([1.0, 2.0]))
    np.testing.assert_allclose(s.n_cycles, 10 * np.array([1.0, 2.0]) / (2 * math.pi))


def test_viscosity_layout_and_hz_equal_moduli_layout(tmp_path: Path) -> None:
    w = 2 * math.pi * 0.5
    a = write(tmp_path, "a.csv", CANON + f"\n1,{w},1,{0.2 * w},{10 * w}\n")
    b = write(tmp_path, "b.csv",
              "time [ms],angular_frequency [Hz],strain_amplitude [-],eta_prime [mPa·s],eta_double_prime [mPa·s]\n"
              "1000,0.5,0.01,10000,200\n")
    sa, sb = read_time_sweep(a), read_time_sweep(b)
    for attr in ("time", "omega", "gamma0", "eta_prime", "eta_double_prime"):
        np.testing.assert_allclose(getattr(sb, attr), getattr(sa, attr), rtol=1e-12)


def test_synthetic_alternative_layout_is_read_in_si() -> None:
    s = read_time_sweep(EXAMPLES / "timesweeps" / "timesweep_g2pct_w50.csv")
    assert s.omega_nominal == pytest.approx(50.0, rel=1e-5)
    assert s.gamma0_nominal == pytest.approx(0.02, rel=1e-2)
    assert s.n == 200
    # plateau level of the model in Pa s (mu_s = 2 Pa s, eta_R ~ 9 at omega*gamma0 = 1)
    assert 15.0 < float(np.median(s.eta_prime[-50:])) < 21.0


@pytest.mark.parametrize("fmt,name", [("trios", "trios_timesweep_g1pct_w50.txt"),
                                      ("anton-paar", "anton_paar_timesweep_g1pct_w50.txt")])
def test_instrument_exports_match_canonical(fmt: str, name: str) -> None:
    ref = read_time_sweep(EXAMPLES / "timesweeps" / "timesweep_g1pct_w50.csv")
    s = read_time_sweep(EXAMPLES / "instrument" / name, fmt)
    assert s.n == ref.n
    for attr in ("time", "omega", "gamma0", "eta_prime", "eta_double_prime"):
        np.testing.assert_allclose(getattr(s, attr), getattr(ref, attr), rtol=2e-5)


def test_instrument_export_without_map_names_missing_columns() -> None:
    path = EXAMPLES / "instrument" / "trios_timesweep_g1pct_w50.txt"
    with pytest.raises(ExperimentFileError) as ei:
        read_time_sweep(path)
    msg = str(ei.value)
    assert str(path) in msg and "pass a column map" in msg


def test_user_column_map_json_and_decimal_comma(tmp_path: Path) -> None:
    data = write(tmp_path, "export.txt",
                 "Sample;glass beads\n"
                 "Zeit (s);Kreisfrequenz (rad/s);Deformation (%);Speichermodul (Pa);Verlustmodul (kPa)\n"
                 "1,5;10;1,0;3,0;0,04\n3,0;10;1,0;3,0;0,041\n")
    cmap = write(tmp_path, "map.json", json.dumps({
        "columns": {"Zeit": "time", "Kreisfrequenz": "angular_frequency", "Deformation": "strain_amplitude",
                    "Speichermodul": "storage_modulus", "Verlustmodul": "loss_modulus"},
        "delimiter": ";", "decimal": ","}))
    s = read_time_sweep(data, str(cmap))
    np.testing.assert_allclose(s.time, [1.5, 3.0])
    np.testing.assert_allclose(s.gamma0, [0.01, 0.01])
    np.testing.assert_allclose(s.eta_prime, [4.0, 4.1])
    # the same with an in-memory map
    s2 = read_time_sweep(data, InstrumentFormat("de", {"Zeit": "time", "Kreisfrequenz": "angular_frequency",
                                                       "Deformation": "strain_amplitude",
                                                       "Speichermodul": "storage_modulus",
                                                       "Verlustmodul": "loss_modulus"}, ";", ","))
    np.testing.assert_allclose(s2.eta_prime, s.eta_prime)


def test_map_to_unknown_key_rejected(tmp_path: Path) -> None:
    p = write(tmp_path, "a.csv", CANON + "\n1,10,2,3,40\n")
    with pytest.raises(ValueError, match="unknown canonical key 'modulus'"):
        read_time_sweep(p, {"G1": "modulus"})


def test_flow_curve_canonical_and_stress_alternative(tmp_path: Path) -> None:
    fc = read_flow_curve(EXAMPLES / "flow_curve.csv")
    assert fc.shear_rate.size == 25 and np.all(np.diff(fc.shear_rate) > 0)
    assert np.all(fc.n1[-5:] < 0)
    p = write(tmp_path, "f.csv", "shear_rate [1/s],shear_stress [kPa]\n10,0.16\n1,0.016\n")
    f2 = read_flow_curve(p)
    np.testing.assert_allclose(f2.shear_rate, [1, 10])
    np.testing.assert_allclose(f2.viscosity, [16.0, 16.0])
    assert np.all(np.isnan(f2.n1))


def test_flow_curve_optional_n1_may_be_empty(tmp_path: Path) -> None:
    p = write(tmp_path, "f.csv", "shear_rate [1/s],viscosity [Pa s],n1 [Pa]\n1,16,\n10,16,-20\n")
    f = read_flow_curve(p)
    assert math.isnan(f.n1[0]) and f.n1[1] == -20.0


# ------------------------------------------------------------------ errors
def _err(tmp_path: Path, text: str, reader=read_time_sweep, fmt=None) -> ExperimentFileError:
    p = write(tmp_path, "bad.csv", text)
    with pytest.raises(ExperimentFileError) as ei:
        reader(p, fmt) if fmt is not None else reader(p)
    assert str(p) in str(ei.value)
    assert ei.value.path == str(p)
    return ei.value


def test_missing_column_named(tmp_path: Path) -> None:
    e = _err(tmp_path, "time [s],angular_frequency [rad/s],strain_amplitude [%],storage_modulus [Pa]\n1,10,2,3\n")
    assert e.row == 1
    assert "missing column 'loss_modulus [Pa]'" in str(e)
    assert str(e).startswith(f"{e.path}, row 1: missing column")


def test_non_numeric_cell_names_file_row_column(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON + "\n1,10,2,3,40\n2,10,2,3,40\n3,10,2,abc,40\n")
    assert (e.row, e.column) == (4, "storage_modulus [Pa]")
    assert str(e) == f"{e.path}, row 4, column 'storage_modulus [Pa]': non-numeric value 'abc'"


def test_row_numbers_count_preamble_lines(tmp_path: Path) -> None:
    e = _err(tmp_path, "# comment line\n\n" + CANON + "\n1,10,2,3,40\n2,10,2,3,n/a\n")
    assert (e.row, e.column) == (5, "loss_modulus [Pa]")


def test_empty_cell(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON + "\n1,10,,3,40\n")
    assert (e.row, e.column, e.reason) == (2, "strain_amplitude [%]", "empty cell")


def test_unknown_unit(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON.replace("[Pa]", "[psi]", 1) + "\n1,10,2,3,40\n")
    assert (e.row, e.column) == (1, "storage_modulus [psi]")
    assert "unknown unit 'psi' for stress" in str(e)


def test_missing_unit(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON.replace(" [%]", "") + "\n1,10,2,3,40\n")
    assert e.column == "strain_amplitude" and "no unit" in str(e)


def test_unknown_unit_in_units_row_reports_that_row(tmp_path: Path) -> None:
    text = ("Step time\tAngular frequency\tOscillation strain\tStorage modulus\tLoss modulus\n"
            "s\trad/s\t%\tPa\tbar\n1\t10\t1\t3\t40\n")
    e = _err(tmp_path, text, fmt="trios")
    assert (e.row, e.column) == (2, "Loss modulus")
    assert "unknown unit 'bar'" in str(e)


def test_non_positive_frequency_and_non_finite(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON + "\n1,0,2,3,40\n")
    assert (e.row, e.column) == (2, "angular_frequency [rad/s]") and "positive" in str(e)
    e = _err(tmp_path, CANON + "\n1,10,2,nan,40\n")
    assert (e.row, e.column) == (2, "storage_modulus [Pa]") and "non-finite" in str(e)


def test_not_a_time_sweep(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON + "\n1,10,1,3,40\n2,10,10,3,40\n")
    assert e.column == "strain_amplitude [%]" and "not a time sweep" in str(e)


def test_time_must_not_decrease(tmp_path: Path) -> None:
    e = _err(tmp_path, CANON + "\n2,10,1,3,40\n1,10,1,3,40\n")
    assert e.column == "time [s]" and "time decreases" in str(e)


def test_empty_file_and_header_only(tmp_path: Path) -> None:
    assert "empty file" in str(_err(tmp_path, "\n\n"))
    e = _err(tmp_path, CANON + "\n")
    assert "no data rows" in str(e) and e.row == 1


def test_flow_curve_errors(tmp_path: Path) -> None:
    e = _err(tmp_path, "shear_rate [1/s],n1 [Pa]\n1,2\n", reader=read_flow_curve)
    assert "missing column 'viscosity [Pa·s]'" in str(e)
    e = _err(tmp_path, "shear_rate [1/s],viscosity [Pa·s]\n1,x\n", reader=read_flow_curve)
    assert (e.row, e.column) == (2, "viscosity [Pa·s]")
