"""Readers for rheometer exports: oscillatory time sweeps and steady flow curves.

Canonical layout (one test per file, comma separated, one header row, then one row
per measured point; see ``docs/EXPERIMENT.md``)::

    time [s],angular_frequency [rad/s],strain_amplitude [%],storage_modulus [Pa],loss_modulus [Pa]
    0.5,50,1.0,3.1,1210.4
    ...

* ``time`` is counted from the start of the oscillation (after the pre-shear).
* Instead of the two moduli a file may give ``eta_prime`` (η' = G''/ω) and
  ``eta_double_prime`` (η'' = G'/ω) in a viscosity unit.
* Units go in square (or round) brackets after the name and are converted to SI
  (:mod:`rheodem.experiment.units`): %, -, Hz or rad/s, Pa, kPa, mPa, Pa·s, mPa·s, cP...
* Steady flow curves: ``shear_rate [1/s]``, ``viscosity [Pa·s]`` (or
  ``shear_stress [Pa]``, then η = σ/γ̇) and optionally
  ``first_normal_stress_difference [Pa]`` (alias ``n1``).

Instrument exports that name columns differently are read with a *column map*
(source column name -> canonical key), e.g. the presets in :data:`FORMATS` for TA
TRIOS and Anton Paar RheoCompass text exports. The reader then finds the header row
anywhere in the file (preambles are skipped), takes units from the header cell or
from a units row right below it, and stops at the first blank line after the data.

Every problem is reported as :class:`ExperimentFileError` naming the file, the row
(1-based line number in the file) and the column (its header text).

(Over 500 lines, one concern: reading rheometer files -- the canonical layout, the instrument
column maps and their unit handling, and the error messages that name line and column.)
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from rheodem.experiment.units import UnknownUnitError, si_factor

__all__ = [
    "ExperimentFileError",
    "ColumnSpec",
    "InstrumentFormat",
    "FORMATS",
    "OSCILLATION_COLUMNS",
    "FLOW_COLUMNS",
    "TimeSweep",
    "FlowCurve",
    "read_table",
    "read_time_sweep",
    "read_flow_curve",
    "load_format",
]


class ExperimentFileError(ValueError):
    """A rheometer file that cannot be read; names the file, row and column.

    Attributes:
        path: the file; row: 1-based line number in the file (None if not row-specific);
        column: header text of the offending column (None if not column-specific);
        reason: the bare message.
    """

    def __init__(self, path: str | Path, reason: str, row: int | None = None,
                 column: str | None = None) -> None:
        self.path = str(path)
        self.reason = reason
        self.row = row
        self.column = column
        where = [self.path]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {reason}")


# ------------------------------------------------------------------------ schema
@dataclass(frozen=True)
class ColumnSpec:
    """A canonical column: key, quantity kind (for units) and accepted aliases."""

    key: str
    kind: str
    aliases: tuple[str, ...] = ()
    positive: bool = False  # values must be > 0


#: canonical columns of an oscillatory time sweep
OSCILLATION_COLUMNS: dict[str, ColumnSpec] = {
    c.key: c
    for c in (
        ColumnSpec("time", "time", ("t", "step_time")),
        ColumnSpec("angular_frequency", "angular_frequency", ("omega", "frequency"), positive=True),
        ColumnSpec("strain_amplitude", "strain", ("gamma0", "strain"), positive=True),
        ColumnSpec("storage_modulus", "stress", ("g_prime", "g'")),
        ColumnSpec("loss_modulus", "stress", ("g_double_prime", "g''")),
        ColumnSpec("eta_prime", "viscosity", ("dynamic_viscosity", "eta'")),
        ColumnSpec("eta_double_prime", "viscosity", ("out_of_phase_viscosity", "eta''")),
    )
}
#: required keys, and the alternative groups of which one must be complete
_OSC_REQUIRED = ("time", "angular_frequency", "strain_amplitude")
_OSC_ALTERNATIVES = (("storage_modulus", "loss_modulus"), ("eta_prime", "eta_double_prime"))

#: canonical columns of a steady flow curve
FLOW_COLUMNS: dict[str, ColumnSpec] = {
    c.key: c
    for c in (
        ColumnSpec("shear_rate", "shear_rate", ("rate", "gamma_dot"), positive=True),
        ColumnSpec("viscosity", "viscosity", ("eta",)),
        ColumnSpec("shear_stress", "stress", ("stress",)),
        ColumnSpec("first_normal_stress_difference", "stress", ("n1", "normal_stress_difference")),
        ColumnSpec("time", "time", ("t",)),
    )
}
_FLOW_REQUIRED = ("shear_rate",)
_FLOW_ALTERNATIVES = (("viscosity",), ("shear_stress",))
_FLOW_OPTIONAL = ("first_normal_stress_difference", "time")


def _norm_name(name: str) -> str:
    """Case- and blank-insensitive form of a column name used for matching."""
    return re.sub(r"[\s_\-]+", "_", name.strip().strip('"').lower()).strip("_")


_HEADER_RE = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")


def _split_header(cell: str) -> tuple[str, str | None]:
    """``"storage_modulus [Pa]"`` -> ``("storage_modulus", "Pa")``; no unit -> None."""
    m = _HEADER_RE.match(cell.strip())
    if m and m.group("name"):
        unit = m.group("u1") if m.group("u1") is not None else m.group("u2")
        return m.group("name").strip(), unit.strip()
    return cell.strip(), None


# ------------------------------------------------------------------- formats
@dataclass(frozen=True)
class InstrumentFormat:
    """How to read a family of exports.

    Attributes:
        name: label.
        columns: source column name -> canonical key (matched case- and
            blank-insensitively; earlier entries win when several map to one key).
        delimiter: field separator; None sniffs tab, then ``;``, then ``,``.
        decimal: decimal separator in numbers (``","`` for some European exports).
        units_row: True if units are in the row below the header, False if in the
            header cells, None to detect (a row below the header whose mapped cells
            are all non-numeric is a units row).
    """

    name: str
    columns: Mapping[str, str] = field(default_factory=dict)
    delimiter: str | None = None
    decimal: str = "."
    units_row: bool | None = None


#: Column maps for common instrument text exports. They follow the column names
#: these programs use by default; exports differ between software versions and
#: user templates, so check a file's header and pass your own map if needed.
FORMATS: dict[str, InstrumentFormat] = {
    "canonical": InstrumentFormat("canonical"),
    # TA Instruments TRIOS "export to text": tab separated, a preamble, a "[step]"
    # block per procedure step, a names row and a units row ("s", "rad/s", "%", "Pa").
    "trios": InstrumentFormat(
        "trios",
        {
            "Step time": "time",
            "Time": "time",
            "Angular frequency": "angular_frequency",
            "Frequency": "angular_frequency",
            "Oscillation strain": "strain_amplitude",
            "Storage modulus": "storage_modulus",
            "Loss modulus": "loss_modulus",
            "Shear rate": "shear_rate",
            "Viscosity": "viscosity",
            "Stress": "shear_stress",
            "First normal stress difference": "first_normal_stress_difference",
            "Normal stress difference": "first_normal_stress_difference",
        },
        delimiter="\t",
    ),
    # Anton Paar RheoCompass / RHEOPLUS table export: tab separated, a project /
    # test preamble, a names row ("Interval data:" in the first cell) and a units
    # row in brackets ("[s]", "[rad/s]", "[%]", "[Pa]", "[Pa·s]", "[1/s]").
    "anton-paar": InstrumentFormat(
        "anton-paar",
        {
            "Interval Time": "time",
            "Time": "time",
            "Angular Frequency": "angular_frequency",
            "Frequency": "angular_frequency",
            "Shear Strain": "strain_amplitude",
            "Storage Modulus": "storage_modulus",
            "Loss Modulus": "loss_modulus",
            "Shear Rate": "shear_rate",
            "Viscosity": "viscosity",
            "Shear Stress": "shear_stress",
            "First Normal Stress Difference": "first_normal_stress_difference",
        },
        delimiter="\t",
    ),
}


def load_format(spec: str | Path | InstrumentFormat | Mapping[str, str] | None) -> InstrumentFormat:
    """Resolve a format: a preset name from :data:`FORMATS`, a JSON file, a map, or None.

    A JSON file holds either a plain ``{"source name": "canonical key"}`` object or
    ``{"columns": {...}, "delimiter": "\\t", "decimal": ",", "units_row": true}``.
    """
    if spec is None:
        return FORMATS["canonical"]
    if isinstance(spec, InstrumentFormat):
        return spec
    if isinstance(spec, Mapping):
        return InstrumentFormat("custom", dict(spec))
    key = str(spec)
    if key in FORMATS:
        return FORMATS[key]
    path = Path(key)
    if not path.is_file():
        raise ValueError(
            f"column map {key!r} is neither a preset ({', '.join(FORMATS)}) nor a file"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ExperimentFileError(path, f"invalid JSON column map: {exc.msg}", row=exc.lineno) from None
    if not isinstance(data, dict):
        raise ExperimentFileError(path, "column map must be a JSON object")
    if "columns" in data and isinstance(data["columns"], dict):
        return InstrumentFormat(
            str(data.get("name", path.stem)),
            {str(k): str(v) for k, v in data["columns"].items()},
            delimiter=data.get("delimiter"),
            decimal=str(data.get("decimal", ".")),
            units_row=data.get("units_row"),
        )
    return InstrumentFormat(path.stem, {str(k): str(v) for k, v in data.items()})


# -------------------------------------------------------------- table reading
def _sniff_delimiter(text: str) -> str:
    head = "\n".join(text.splitlines()[:50])
    if "\t" in head:
        return "\t"
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    if first.count(";") > first.count(","):
        return ";"
    return ","


def _to_float(cell: str, decimal: str) -> float:
    s = cell.strip().strip('"')
    if decimal != ".":
        s = s.replace(".", "").replace(decimal, ".") if s.count(decimal) == 1 else s
    return float(s)


def _is_number(cell: str, decimal: str) -> bool:
    try:
        _to_float(cell, decimal)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class _Found:
    key: str
    index: int
    header: str  # header text as in the file (for messages)
    unit: str | None


def _match_row(cells: Sequence[str], specs: Mapping[str, ColumnSpec],
               colmap: Mapping[str, str]) -> dict[str, _Found]:
    """Canonical keys found in a candidate header row (first occurrence wins)."""
    user = {_norm_name(k): v for k, v in colmap.items()}
    user_order = {_norm_name(k): i for i, k in enumerate(colmap)}
    alias: dict[str, str] = {}
    for spec in specs.values():
        alias[_norm_name(spec.key)] = spec.key
        for a in spec.aliases:
            alias.setdefault(_norm_name(a), spec.key)
    found: dict[str, tuple[int, _Found]] = {}
    for i, raw in enumerate(cells):
        if not raw.strip():
            continue
        name, unit = _split_header(raw)
        full, short = _norm_name(raw), _norm_name(name)
        key, prio = None, 0
        for cand in (full, short):
            if cand in user:
                key, prio = user[cand], user_order[cand]
                break
        if key is None:
            key = alias.get(short)
            prio = len(user) + i
        if key is None or key not in specs:
            continue
        if key not in found or prio < found[key][0]:
            found[key] = (prio, _Found(key, i, raw.strip(), unit))
    return {k: v[1] for k, v in found.items()}


def read_table(
    path: str | Path,
    specs: Mapping[str, ColumnSpec],
    required: Sequence[str],
    alternatives: Sequence[Sequence[str]] = (),
    optional: Sequence[str] = (),
    fmt: str | Path | InstrumentFormat | Mapping[str, str] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read the columns of a rheometer table in SI units.

    Args:
        path: the file.
        specs: canonical columns that may be read.
        required: keys that must be present.
        alternatives: groups of keys of which the first complete group is read.
        optional: keys read if present (empty cells become NaN).
        fmt: column map / instrument format (see :func:`load_format`).

    Returns:
        ``(columns, headers)``: key -> float array in SI units, and key -> header
        text as found in the file.

    Raises:
        ExperimentFileError: unreadable file, missing column, unknown unit, empty or
            non-numeric or non-finite cell in a read column, non-positive value in a
            column that must be positive, or no data rows.
    """
    path = Path(path)
    form = load_format(fmt)
    for src, key in form.columns.items():
        if key not in specs and key not in OSCILLATION_COLUMNS and key not in FLOW_COLUMNS:
            raise ValueError(f"column map: {src!r} maps to unknown canonical key {key!r}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise ExperimentFileError(path, f"cannot read file: {exc.strerror or exc}") from None
    delim = form.delimiter or _sniff_delimiter(text)
    reader = csv.reader(io.StringIO(text), delimiter=delim)
    rows: list[tuple[int, list[str]]] = []
    for cells in reader:
        rows.append((reader.line_num, cells))
    if not any(any(c.strip() for c in cells) for _, cells in rows):
        raise ExperimentFileError(path, "empty file")

    groups = [tuple(required) + tuple(g) for g in alternatives] or [tuple(required)]
    header_at, chosen, found = None, None, {}
    best: tuple[int, int, dict[str, _Found]] | None = None
    for r, (line, cells) in enumerate(rows):
        f = _match_row(cells, specs, form.columns)
        if not f:
            continue
        if best is None or len(f) > len(best[2]):
            best = (r, line, f)
        for g in groups:
            if all(k in f for k in g):
                header_at, chosen, found = r, g, f
                break
        if header_at is not None:
            break
    if header_at is None:
        if best is None:
            first = next((ln for ln, c in rows if any(x.strip() for x in c)), 1)
            raise ExperimentFileError(
                path,
                "no header row with the expected columns; need "
                + " and ".join(_describe_group(g, specs) for g in groups[:1])
                + (" (or " + "; or ".join(_describe_group(g, specs) for g in groups[1:]) + ")"
                   if len(groups) > 1 else "")
                + "; pass a column map for instrument exports",
                row=first,
            )
        _, line, f = best
        missing = min((tuple(k for k in g if k not in f) for g in groups), key=len)
        raise ExperimentFileError(
            path,
            "missing column" + ("s " if len(missing) > 1 else " ")
            + ", ".join(repr(_expected_header(k, specs)) for k in missing)
            + "; found " + ", ".join(repr(x.header) for x in f.values())
            + "; pass a column map for instrument exports",
            row=line,
        )
    assert chosen is not None
    keys = list(chosen) + [k for k in optional if k in found]
    cols = {k: found[k] for k in keys}

    header_line, header_cells = rows[header_at]
    data_start = header_at + 1
    # a units row directly below the header?
    units_from_row: dict[str, str] = {}
    use_units_row = form.units_row
    if data_start < len(rows):
        nxt_line, nxt = rows[data_start]
        cells_below = [nxt[c.index] if c.index < len(nxt) else "" for c in cols.values()]
        looks_like_units = any(x.strip() for x in cells_below) and not any(
            _is_number(x, form.decimal) for x in cells_below if x.strip()
        )
        if use_units_row is None:
            use_units_row = looks_like_units and all(c.unit is None for c in cols.values())
        if use_units_row:
            units_from_row = {k: cells_below[i].strip() for i, k in enumerate(cols)}
            data_start += 1
    units: dict[str, str] = {}
    factors: dict[str, float] = {}
    for k, c in cols.items():
        unit = units_from_row.get(k) or c.unit
        if unit is None or not unit.strip():
            raise ExperimentFileError(
                path,
                f"no unit for {k.replace('_', ' ')}; write it in brackets, e.g. "
                f"{_expected_header(k, specs)!r}",
                row=header_line, column=c.header,
            )
        try:
            factors[k] = si_factor(unit, specs[k].kind)
        except UnknownUnitError as exc:
            raise ExperimentFileError(
                path, str(exc),
                row=rows[data_start - 1][0] if units_from_row else header_line,
                column=c.header,
            ) from None
        units[k] = unit

    values: dict[str, list[float]] = {k: [] for k in cols}
    lines: list[int] = []
    started = False
    for line, cells in rows[data_start:]:
        if not any(x.strip() for x in cells):
            if started:
                break
            continue
        if not started and cells and cells[0].strip().startswith("["):
            continue
        if started and cells and cells[0].strip().startswith("["):
            break  # next TRIOS step block
        started = True
        lines.append(line)
        for k, c in cols.items():
            cell = cells[c.index] if c.index < len(cells) else ""
            if not cell.strip():
                if k in optional:
                    values[k].append(math.nan)
                    continue
                raise ExperimentFileError(path, "empty cell", row=line, column=c.header)
            try:
                v = _to_float(cell, form.decimal)
            except ValueError:
                raise ExperimentFileError(
                    path, f"non-numeric value {cell.strip()!r}", row=line, column=c.header
                ) from None
            if not math.isfinite(v):
                raise ExperimentFileError(path, f"non-finite value {cell.strip()!r}",
                                          row=line, column=c.header)
            if specs[k].positive and v <= 0.0:
                raise ExperimentFileError(path, f"value must be positive, got {cell.strip()}",
                                          row=line, column=c.header)
            values[k].append(v)
    if not lines:
        raise ExperimentFileError(path, "no data rows below the header", row=header_line)
    out = {k: np.asarray(v, dtype=np.float64) * factors[k] for k, v in values.items()}
    headers = {k: c.header for k, c in cols.items()}
    return out, headers


def _expected_header(key: str, specs: Mapping[str, ColumnSpec]) -> str:
    default_units = {"time": "s", "angular_frequency": "rad/s", "strain": "%", "stress": "Pa",
                     "viscosity": "Pa·s", "shear_rate": "1/s"}
    return f"{key} [{default_units[specs[key].kind]}]"


def _describe_group(g: Iterable[str], specs: Mapping[str, ColumnSpec]) -> str:
    return ", ".join(repr(_expected_header(k, specs)) for k in g)


# ------------------------------------------------------------------- objects
@dataclass(frozen=True)
class TimeSweep:
    """One oscillatory time sweep at (nominally) fixed strain amplitude and frequency.

    Attributes:
        source: file it was read from (or a label).
        time: ``(N,)`` time since the start of the oscillation [s].
        omega: ``(N,)`` angular frequency [rad/s].
        gamma0: ``(N,)`` strain amplitude [-] (a fraction: 1 % is 0.01).
        eta_prime: ``(N,)`` dynamic viscosity η' = G''/ω [Pa·s].
        eta_double_prime: ``(N,)`` out-of-phase viscosity η'' = G'/ω [Pa·s].
    """

    source: str
    time: np.ndarray
    omega: np.ndarray
    gamma0: np.ndarray
    eta_prime: np.ndarray
    eta_double_prime: np.ndarray

    @property
    def n(self) -> int:
        """Number of points."""
        return int(self.time.size)

    @property
    def omega_nominal(self) -> float:
        """Median angular frequency [rad/s]."""
        return float(np.median(self.omega))

    @property
    def gamma0_nominal(self) -> float:
        """Median strain amplitude [-]."""
        return float(np.median(self.gamma0))

    @property
    def max_rate(self) -> float:
        """Maximal shear rate ω γ0 [1/s]."""
        return self.omega_nominal * self.gamma0_nominal

    @property
    def storage_modulus(self) -> np.ndarray:
        """G' = ω η'' [Pa]."""
        return self.omega * self.eta_double_prime

    @property
    def loss_modulus(self) -> np.ndarray:
        """G'' = ω η' [Pa]."""
        return self.omega * self.eta_prime

    @property
    def eta_star(self) -> np.ndarray:
        """|η*| = sqrt(η'^2 + η''^2) [Pa·s]."""
        return np.hypot(self.eta_prime, self.eta_double_prime)

    @property
    def n_cycles(self) -> np.ndarray:
        """Cycles completed at each point, ∫ ω/(2π) dt from t = 0 [-].

        The first point contributes ω(t_0) t_0 / 2π; later intervals are integrated
        with the trapezoidal rule (exact for constant ω).
        """
        f = self.omega / (2.0 * math.pi)
        inc = np.empty_like(f)
        inc[0] = f[0] * self.time[0]
        inc[1:] = 0.5 * (f[1:] + f[:-1]) * np.diff(self.time)
        return np.cumsum(inc)

    @property
    def gamma_tot(self) -> np.ndarray:
        """Accumulated strain γ_tot = 4 γ0 n_cyc = ∫ (2/π) γ0 ω dt [-]."""
        r = 4.0 * self.gamma0 * self.omega / (2.0 * math.pi)
        inc = np.empty_like(r)
        inc[0] = r[0] * self.time[0]
        inc[1:] = 0.5 * (r[1:] + r[:-1]) * np.diff(self.time)
        return np.cumsum(inc)


@dataclass(frozen=True)
class FlowCurve:
    """A steady-shear flow curve.

    Attributes:
        source: file it was read from.
        shear_rate: ``(N,)`` γ̇ [1/s].
        viscosity: ``(N,)`` η [Pa·s].
        n1: ``(N,)`` first normal stress difference N1 [Pa] (NaN where not measured).
    """

    source: str
    shear_rate: np.ndarray
    viscosity: np.ndarray
    n1: np.ndarray

    @property
    def shear_stress(self) -> np.ndarray:
        """σ = η γ̇ [Pa]."""
        return self.viscosity * self.shear_rate


def read_time_sweep(path: str | Path, fmt: str | Path | InstrumentFormat | Mapping[str, str] | None = None,
                    rel_tol: float = 0.05) -> TimeSweep:
    """Read one oscillatory time sweep (see the module docstring for the layout).

    Args:
        path: CSV/text file.
        fmt: column map or instrument format (:func:`load_format`).
        rel_tol: largest allowed relative spread ``max/min - 1`` of the angular
            frequency and strain amplitude within the file (a time sweep holds both
            fixed; a larger spread means a frequency or amplitude sweep).

    Raises:
        ExperimentFileError: see :func:`read_table`; also when time decreases or
            ω or γ0 vary beyond ``rel_tol``.
    """
    cols, headers = read_table(path, OSCILLATION_COLUMNS, _OSC_REQUIRED, _OSC_ALTERNATIVES, fmt=fmt)
    t = cols["time"]
    if t.size > 1 and np.any(np.diff(t) < 0):
        i = int(np.argmax(np.diff(t) < 0)) + 1
        raise ExperimentFileError(path, f"time decreases ({t[i-1]:g} s -> {t[i]:g} s) at data point {i + 1}",
                                  column=headers["time"])
    for key in ("angular_frequency", "strain_amplitude"):
        v = cols[key]
        spread = float(v.max() / v.min() - 1.0)
        if spread > rel_tol:
            raise ExperimentFileError(
                path,
                f"not a time sweep: {key.replace('_', ' ')} varies by {100 * spread:.1f} % "
                f"(limit {100 * rel_tol:g} %); one (gamma0, omega) per file",
                column=headers[key],
            )
    omega = cols["angular_frequency"]
    if "storage_modulus" in cols:
        eta1 = cols["loss_modulus"] / omega
        eta2 = cols["storage_modulus"] / omega
    else:
        eta1, eta2 = cols["eta_prime"], cols["eta_double_prime"]
    return TimeSweep(str(path), t, omega, cols["strain_amplitude"], eta1, eta2)


def read_flow_curve(path: str | Path, fmt: str | Path | InstrumentFormat | Mapping[str, str] | None = None) -> FlowCurve:
    """Read a steady flow curve: γ̇, η (or σ) and optionally N1; sorted by rate."""
    cols, _ = read_table(path, FLOW_COLUMNS, _FLOW_REQUIRED, _FLOW_ALTERNATIVES, _FLOW_OPTIONAL, fmt=fmt)
    rate = cols["shear_rate"]
    eta = cols["viscosity"] if "viscosity" in cols else cols["shear_stress"] / rate
    n1 = cols.get("first_normal_stress_difference", np.full(rate.shape, np.nan))
    order = np.argsort(rate, kind="stable")
    return FlowCurve(str(path), rate[order], eta[order], n1[order])
