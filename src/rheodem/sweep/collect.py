"""Collection: one table row per case of a sweep directory.

:func:`collect` reads every ``SWEEP_DIR/cases/<hash>/`` and returns one row per case:

- ``case`` (the hash), ``sweep`` (the sweep's name), ``status`` (``finished``,
  ``failed``, ``incomplete`` -- interrupted, resumable -- or ``pending``), ``error``;
- the swept parameters under their dotted keys (``repulsion.sr``, ``system.seed``, ...);
- the derived groups of ``run.json`` (``stokes_number``, ``repulsion_force``, ...;
  computed from the configuration when the run never started);
- for finished cases, the fields of ``rheodem analyze --json``
  (:meth:`rheodem.analysis.summary.RunAnalysis.to_dict`) under the same names: scalars
  as they are (``flow``, ``eta_r``, ``eta_star``, ``sr_repl``, ``sr_attr``,
  ``median_gap``, ``steady``, ...), tables flattened with dots (``budget.lubrication``,
  ``budget_values.lubrication.value``), ``warnings`` joined by `` | ``, the gap histogram
  as two JSON-list text columns ``gap_histogram.edges`` and ``gap_histogram.counts``
  (pairs pooled over ``n_frames_used`` frames). Other list-valued fields
  (per-cycle series, histograms, fabric tensors) stay in the case's ``analysis.json``.
  A name that is both a group and an analysis field (``sr_repl``, ``reference_rate``)
  holds the analysis value, which equals the group by construction.

- ``n_cycles_run`` (whole cycles in the stress log of an oscillatory case, finished or
  incomplete), ``stop_reason`` and ``stop_cycle`` (``stop_strain`` in SS) from run.json's
  ``stop`` record ({"reason": "steady" | "cap" | "end" | ..., "cycle": n} when the engine
  wrote it; empty otherwise).

:func:`collect_tables` also returns the long per-cycle table (:class:`CycleTable`, one
row per case and cycle of every finished or incomplete oscillatory case; columns
:data:`CYCLE_VALUE_COLUMNS` after the case's constants), computed from each case's
``stress.csv`` (:class:`rheodem.analysis.cycles.CycleViscosity`) and cached in the
case's ``cycles.npz`` (recomputed when ``stress.csv`` changes); :func:`write_cycle_tables`
writes it as ``cycles.csv`` and ``cycles.parquet``.

Empty cells are fields that do not apply (``sr_attr`` of a purely repulsive case,
``eta_r`` of an oscillatory one) or cases that did not finish. The analysis of each
case is cached in ``analysis.json`` next to its run and recomputed when the run's
files or the analysis settings change.

:func:`write_tables` writes ``results.csv`` (always) and ``results.parquet`` (needs
pyarrow: ``pip install 'rheodem[sweep]'``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from rheodem.sweep.execute import CASE_FILE, OUTCOME_FILE, inspect_case

__all__ = ["collect", "collect_tables", "write_tables", "read_results_csv", "table_columns", "case_rows_analysis",
           "case_cycles", "CycleTable", "write_cycle_tables", "read_cycle_table", "ParquetUnavailable",
           "ANALYSIS_FILE", "CYCLES_FILE", "STRING_COLUMNS", "CYCLE_VALUE_COLUMNS", "INSTALL_HINT"]

ANALYSIS_FILE = "analysis.json"
#: Per-case cache of the per-cycle viscosities (numpy ``.npz``), next to ``analysis.json``.
CYCLES_FILE = "cycles.npz"
_CYCLES_VERSION = 1
#: Columns that are always text (a hash such as ``120e45678901`` must not become a number).
STRING_COLUMNS = frozenset({"case", "sweep", "status", "error", "flow", "warnings", "analysis_error",
                            "msd_lag_unit", "msd_dims", "gap_histogram.edges", "gap_histogram.counts",
                            "kind", "stop_reason", "cycles_error"})
#: Per-cycle columns of the cycle table (after the case constants): cycle number n (1-based),
#: accumulated strain 4 gamma0 n, eta', eta'', |eta*| and eta'_c of each contribution (relative).
CYCLE_VALUE_COLUMNS = ("n", "gamma_tot", "eta_prime", "eta_double_prime", "eta_star", "eta_prime_stokes",
                       "eta_prime_lubrication", "eta_prime_contact", "eta_prime_repulsion", "eta_prime_attraction")
#: Case constants of the cycle table, after ``case, sweep, status`` and the swept dotted keys.
CYCLE_CASE_COLUMNS = ("flow", "kind", "strain_amplitude", "angular_frequency", "size_ratio", "sr_repl", "sr_attr")
INSTALL_HINT = "pip install 'rheodem[sweep]'  (or: pip install pyarrow)"
_FIRST = ("case", "sweep", "status", "error")
_DROP = {"path"}  # absolute path of the run: not portable; the case hash identifies it


class ParquetUnavailable(RuntimeError):
    """pyarrow is not installed, so ``results.parquet`` cannot be written."""


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _stamp(case_dir: Path) -> list[list[Any]]:
    """Size and modification time of the run's files: the cache key of ``analysis.json``."""
    out = []
    for name in ("run.json", "stress.csv", "trajectory.gsd"):
        try:
            st = (case_dir / name).stat()
            out.append([name, st.st_size, st.st_mtime_ns])
        except OSError:
            out.append([name, None, None])
    return out


def _number(v: Any) -> Any:
    """``"inf"`` (JSON's stand-in for infinity in run.json) -> float inf."""
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    return v


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Scalars kept, dicts flattened with dots, lists dropped (except lists of strings: joined)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if name in _DROP:
            continue
        if name == "gap_histogram" and isinstance(v, dict):
            # kept in the table (compact JSON lists) so that Fig. 4 can be drawn from it alone
            out["gap_histogram.edges"] = json.dumps([round(float(x), 10) for x in v.get("edges", [])])
            out["gap_histogram.counts"] = json.dumps([int(x) for x in v.get("counts", [])])
        elif isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        elif isinstance(v, list):
            if v and all(isinstance(x, str) for x in v):
                out[name] = " | ".join(v)
            elif not v and k == "warnings":
                out[name] = None
        else:
            out[name] = v
    return out


def case_rows_analysis(case_dir: str | Path, settings: dict[str, Any] | None = None,
                       refresh: bool = False) -> dict[str, Any]:
    """The ``analyze --json`` dict of a finished case, cached in ``analysis.json``.

    Args:
        case_dir: the case (run) directory.
        settings: keyword arguments of :func:`rheodem.analysis.summary.analyze_run`.
        refresh: recompute even when the cache is current.
    """
    d = Path(case_dir)
    settings = dict(settings or {})
    stamp = _stamp(d)
    cache = _read_json(d / ANALYSIS_FILE)
    if (not refresh and cache is not None and cache.get("settings") == settings
            and cache.get("source") == stamp and isinstance(cache.get("result"), dict)):
        return cache["result"]
    from rheodem.analysis.summary import analyze_run

    result = analyze_run(d, **settings).to_dict()
    tmp = d / (ANALYSIS_FILE + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps({"settings": settings, "source": stamp, "result": result}, allow_nan=False) + "\n")
    tmp.replace(d / ANALYSIS_FILE)
    return result


def case_cycles(case_dir: str | Path, strain_amplitude: float, angular_frequency: float,
                refresh: bool = False) -> dict[str, np.ndarray] | None:
    """Per-cycle viscosities of an oscillatory case from its ``stress.csv``, cached in ``cycles.npz``.

    The cache is keyed on the size and modification time of ``stress.csv`` (taken before
    it is read, so rows appended meanwhile make the next call recompute) and on
    (gamma0, omega). A running or interrupted run's log is fine: its torn last line is
    ignored and its whole cycles are valid.

    Returns:
        ``{"n": int64 cycle numbers (1-based), "eta_prime", "eta_double_prime",
        "eta_prime_<c>" for c in stokes, lubrication, contact, repulsion, attraction}``
        (float64, nan where the log lacks a contribution), or None without ``stress.csv``.
    """
    from rheodem.analysis.cycles import CycleViscosity, read_stress_columns

    d = Path(case_dir)
    src = d / "stress.csv"
    try:
        st = src.stat()
    except OSError:
        return None
    key = json.dumps({"version": _CYCLES_VERSION, "stress.csv": [st.st_size, st.st_mtime_ns],
                      "strain_amplitude": float(strain_amplitude), "angular_frequency": float(angular_frequency)})
    cache = d / CYCLES_FILE
    if not refresh and cache.is_file():
        try:
            with np.load(cache, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    return {k: z[k] for k in z.files if k != "key"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # unreadable cache: recomputed
    cv = CycleViscosity(strain_amplitude, angular_frequency).compute(read_stress_columns(src))
    out: dict[str, np.ndarray] = {"n": cv.n, "eta_prime": cv.eta_prime, "eta_double_prime": cv.eta_double_prime}
    for c, v in cv.eta_prime_contributions.items():
        out[f"eta_prime_{c}"] = np.full(cv.n_cycles, np.nan) if v is None else v
    tmp = d / (CYCLES_FILE + f".tmp{os.getpid()}")
    try:
        with tmp.open("wb") as fh:
            np.savez(fh, key=np.array(key), **out)
        tmp.replace(cache)
    except OSError:  # a read-only case directory still gives its cycles
        tmp.unlink(missing_ok=True)
    return out


def _status(case_dir: Path, config: dict[str, Any] | None) -> str:
    state = inspect_case(case_dir, config)
    return {"finished": "finished", "failed": "failed", "conflict": "failed", "resume": "incomplete"}.get(
        state, "pending")


def _groups(case_dir: Path, config: dict[str, Any] | None) -> dict[str, Any]:
    meta = _read_json(case_dir / "run.json")
    if meta and isinstance(meta.get("groups"), dict):
        return {k: _number(v) for k, v in meta["groups"].items()}
    if config is None:
        return {}
    from rheodem.protocol.groups import derived_groups

    try:
        return derived_groups(config)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return {}


def _error(case_dir: Path) -> str | None:
    for name in (OUTCOME_FILE, "run.json"):
        doc = _read_json(case_dir / name)
        if doc and doc.get("error"):
            return str(doc["error"])
    return None


def collect(sweep_dir: str | Path, *, window: int | None = None, max_frames: int | None = None,
            refresh: bool = False, progress: bool = False) -> list[dict[str, Any]]:
    """One row per case of ``SWEEP_DIR/cases`` (see the module docstring), in sweep order.

    Args:
        sweep_dir: the sweep directory.
        window: plateau window of the analysis (cycles in OS; as ``rheodem analyze --window``).
        max_frames: analyse at most this many trajectory frames per case.
        refresh: recompute every analysis and per-cycle table, ignoring the caches.
        progress: print one line per analysed case on stderr.

    Raises:
        FileNotFoundError: ``sweep_dir`` has no ``cases`` folder.
    """
    return _collect(sweep_dir, window=window, max_frames=max_frames, refresh=refresh, progress=progress)[0]


def collect_tables(sweep_dir: str | Path, *, window: int | None = None, max_frames: int | None = None,
                   refresh: bool = False, progress: bool = False) -> tuple[list[dict[str, Any]], "CycleTable"]:
    """:func:`collect`'s rows and the per-cycle table of the same cases (same arguments)."""
    rows, blocks = _collect(sweep_dir, window=window, max_frames=max_frames, refresh=refresh, progress=progress)
    return rows, CycleTable.from_cases(blocks)


def _progress_value(v: Any) -> int | float | None:
    """A cycle count or strain of the stop record: int when integral (to 1e-6), else float."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(f):
        return None
    r = round(f)
    return int(r) if abs(f - r) <= 1e-6 * max(1.0, abs(f)) else f


def _stop(meta: dict[str, Any] | None) -> dict[str, Any]:
    """``stop_reason``, ``stop_cycle`` (OS) and ``stop_strain`` (SS) from run.json's ``stop`` record
    (``{"reason": "steady" | "cap" | "end" | "signal" | ..., "cycle": n}`` or ``"strain": s``)."""
    stop = (meta or {}).get("stop")
    out: dict[str, Any] = {"stop_reason": None, "stop_cycle": None}
    if not isinstance(stop, dict):
        return out
    reason = stop.get("reason")
    out["stop_reason"] = None if reason is None else str(reason)
    out["stop_cycle"] = _progress_value(stop.get("cycle"))
    if stop.get("strain") is not None:
        out["stop_strain"] = _progress_value(stop.get("strain"))
    return out


def _collect(sweep_dir: str | Path, *, window: int | None, max_frames: int | None, refresh: bool,
             progress: bool) -> tuple[list[dict[str, Any]], list[tuple[dict[str, Any], dict[str, Any], dict]]]:
    import sys

    root = Path(sweep_dir)
    cases_dir = root / "cases"
    if not cases_dir.is_dir():
        raise FileNotFoundError(f"{root}: no 'cases' folder (not a sweep directory?)")
    status_doc = _read_json(root / "sweep.json") or {}
    settings = {"window": window, "max_frames": max_frames}
    # the cases of the sweep as last run: directories left by an earlier expansion (another
    # code version's defaults give other hashes) are not part of it and are not collected
    current = {c.get("hash") for c in status_doc.get("cases", []) if isinstance(c, dict)}
    entries = []
    for d in sorted(p for p in cases_dir.iterdir() if (p / CASE_FILE).is_file()):
        if current and d.name not in current:
            continue
        case = _read_json(d / CASE_FILE)
        if case is None:
            continue
        entries.append((case.get("index", 0), d.name, d, case))
    entries.sort(key=lambda e: (e[0], e[1]))
    rows = []
    blocks: list[tuple[dict[str, Any], dict[str, Any], dict]] = []
    for k, (_, name, d, case) in enumerate(entries):
        config = case.get("config")
        meta = _read_json(d / "run.json")
        row: dict[str, Any] = {"case": name, "sweep": case.get("sweep") or status_doc.get("sweep") or root.name}
        row["status"] = _status(d, config)
        row["error"] = _error(d) if row["status"] == "failed" else None
        row.update(case.get("params") or {})
        row.update(_groups(d, config))
        flow = ((config or (meta or {}).get("config") or {}).get("flow") or {})
        oscillatory = flow.get("type") == "oscillatory"
        row["n_cycles_run"] = None
        row.update(_stop(meta))
        cyc = None
        if oscillatory and row["status"] in ("finished", "incomplete"):
            try:
                cyc = case_cycles(d, float(flow["strain_amplitude"]), float(flow["angular_frequency"]),
                                  refresh=refresh)
                row["n_cycles_run"] = 0 if cyc is None else int(cyc["n"].size)
            except Exception as exc:  # a broken log must not stop the table
                row["cycles_error"] = f"{type(exc).__name__}: {exc}"
        if row["status"] == "finished":
            if progress:
                print(f"collect: analysing {k + 1}/{len(entries)} {name}", file=sys.stderr, flush=True)
            try:
                row.update(_flatten(case_rows_analysis(d, settings, refresh=refresh)))
            except Exception as exc:  # a broken run must not stop the table
                row["analysis_error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
        if cyc is not None and cyc["n"].size:
            blocks.append((row, case.get("params") or {}, {"flow": flow, "config": config or {}, "cycles": cyc}))
    return rows, blocks


# ------------------------------------------------------------------ cycle table
def _scalar(v: Any) -> Any:
    """numpy scalar -> Python; nan -> None."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


class CycleTable:
    """The long per-cycle table: one row per (case, cycle), columns as numpy arrays.

    Numeric columns are float64 (nan = empty cell; ``n`` is int64), text and mixed
    columns are object arrays (None = empty). Rows of a case are contiguous, in cycle
    order. Columns: ``case, sweep, status``, the swept dotted keys, the case constants
    ``flow, kind, strain_amplitude, angular_frequency, size_ratio, sr_repl, sr_attr``
    (:data:`CYCLE_CASE_COLUMNS`; ``sr_attr`` is the case's measured value, empty until
    it finished), then :data:`CYCLE_VALUE_COLUMNS`.

    Args:
        columns: name -> ``(n_rows,)`` array (all of the same length).
    """

    def __init__(self, columns: dict[str, np.ndarray]):
        lengths = {len(v) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"CycleTable: columns of different lengths {sorted(lengths)}")
        self.columns = dict(columns)

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __repr__(self) -> str:
        return f"CycleTable({len(self)} rows, {len(self.cases())} cases, {len(self.columns)} columns)"

    def cases(self) -> list[str]:
        """Case hashes in order of first appearance."""
        if "case" not in self.columns or not len(self):
            return []
        c = self.columns["case"]
        _, first = np.unique(c.astype(str), return_index=True)
        return [str(c[i]) for i in np.sort(first)]

    def by_case(self) -> dict[str, np.ndarray]:
        """Case hash -> row indices (in table order)."""
        if "case" not in self.columns or not len(self):
            return {}
        c = self.columns["case"].astype(str)
        order = np.argsort(c, kind="stable")
        keys, starts = np.unique(c[order], return_index=True)
        bounds = list(starts[1:]) + [c.size]
        groups = {str(k): order[s:e] for k, s, e in zip(keys, starts, bounds)}
        return {k: groups[k] for k in self.cases()}

    def case_constants(self, rows: np.ndarray) -> dict[str, Any]:
        """The non-per-cycle columns of the first of ``rows`` (Python scalars, nan -> None)."""
        i = int(rows[0])
        return {k: _scalar(v[i]) for k, v in self.columns.items() if k not in CYCLE_VALUE_COLUMNS}

    @classmethod
    def from_cases(cls, blocks: list[tuple[dict[str, Any], dict[str, Any], dict]]) -> "CycleTable":
        """Assemble the table from (result row, swept params, {flow, config, cycles}) per case."""
        from rheodem.figures.sweep import case_kind

        counts = np.array([b[2]["cycles"]["n"].size for b in blocks], dtype=np.int64)
        params: list[str] = []
        for _, p, _ in blocks:
            params.extend(k for k in p if k not in params)
        const: dict[str, list[Any]] = {c: [] for c in ("case", "sweep", "status", *params, *CYCLE_CASE_COLUMNS)}
        for row, p, extra in blocks:
            flow, cfg = extra["flow"], extra["config"]
            const["case"].append(row["case"])
            const["sweep"].append(row.get("sweep"))
            const["status"].append(row.get("status"))
            for k in params:
                const[k].append(p.get(k))
            const["flow"].append(flow.get("type"))
            const["kind"].append(case_kind(row))
            const["strain_amplitude"].append(flow.get("strain_amplitude"))
            const["angular_frequency"].append(flow.get("angular_frequency"))
            const["size_ratio"].append(((cfg.get("system") or {}).get("size_ratio")))
            const["sr_repl"].append(row.get("sr_repl"))
            const["sr_attr"].append(row.get("sr_attr"))
        cols: dict[str, np.ndarray] = {}
        for k, vals in const.items():
            cols[k] = np.repeat(_case_array(vals), counts)
        cyc = [b[2]["cycles"] for b in blocks]
        n = np.concatenate([c["n"] for c in cyc]).astype(np.int64) if cyc else np.empty(0, np.int64)
        g0 = np.repeat(np.array([_num(v) for v in const["strain_amplitude"]], float), counts)
        e1 = _cat(cyc, "eta_prime")
        e2 = _cat(cyc, "eta_double_prime")
        cols.update(n=n, gamma_tot=4.0 * g0 * n, eta_prime=e1, eta_double_prime=e2, eta_star=np.hypot(e1, e2))
        for c in CYCLE_VALUE_COLUMNS[5:]:
            cols[c] = _cat(cyc, c)
        return cls(cols)

    @classmethod
    def concat(cls, tables: Iterable["CycleTable"]) -> "CycleTable":
        """Rows of several tables (union of the columns; missing cells empty)."""
        tables = [t for t in tables if len(t)]
        if not tables:
            return cls({})
        names: list[str] = []
        for t in tables:
            names.extend(k for k in t.names if k not in names)
        cols = {}
        for k in names:
            parts = []
            for t in tables:
                if k in t:
                    parts.append(t[k])
                elif k == "n":
                    parts.append(np.zeros(len(t), np.int64))
                else:
                    parts.append(np.full(len(t), None, dtype=object))
            if any(p.dtype == object for p in parts):
                parts = [p.astype(object) if p.dtype != object else p for p in parts]
                parts = [np.where(_isnan_obj(p), None, p) for p in parts]
            cols[k] = np.concatenate(parts)
        return cls(cols)


def _isnan_obj(a: np.ndarray) -> np.ndarray:
    return np.array([isinstance(v, float) and math.isnan(v) for v in a], dtype=bool)


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _cat(cyc: list[dict[str, np.ndarray]], name: str) -> np.ndarray:
    if not cyc:
        return np.empty(0)
    return np.concatenate([np.asarray(c.get(name, np.full(c["n"].size, np.nan)), dtype=np.float64) for c in cyc])


def _case_array(vals: list[Any]) -> np.ndarray:
    """Per-case values -> float64 (numbers, None as nan), int64 (integers, no None) or object."""
    if vals and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in vals):
        return np.array(vals, dtype=np.int64)
    if all(v is None or (isinstance(v, (int, float, np.number)) and not isinstance(v, bool)) for v in vals) \
            and any(v is not None for v in vals):
        return np.array([math.nan if v is None else float(v) for v in vals], dtype=np.float64)
    out = np.empty(len(vals), dtype=object)
    out[:] = [None if isinstance(v, float) and math.isnan(v) else v for v in vals]
    return out


def _arrow_table(table: CycleTable):
    import pyarrow as pa

    cols = {}
    for k, v in table.columns.items():
        if v.dtype == object:
            cols[k] = _parquet_array(list(v))
        elif v.dtype.kind == "f":
            cols[k] = pa.array(v, from_pandas=True)  # nan -> null (an empty cell)
        else:
            cols[k] = pa.array(v)
    return pa.table(cols)


def _csv_cells(v: np.ndarray) -> list[str]:
    if v.dtype.kind == "f":
        return ["" if math.isnan(x) else repr(x) for x in v.tolist()]
    if v.dtype.kind in "iub":
        return [str(x) for x in v.tolist()]
    return [_cell(x) for x in v.tolist()]


def write_cycle_tables(table: CycleTable, out_dir: str | Path, stem: str = "cycles",
                       parquet: bool = True) -> tuple[Path, Path | None]:
    """Write ``OUT/<stem>.csv`` and (``parquet``) ``OUT/<stem>.parquet``; returns both paths.

    With pyarrow the CSV is written by its multi-threaded writer (~2 s per 10^6 rows;
    text cells quoted, empty cells for missing values); without it by the csv module
    (slower, same content), and :class:`ParquetUnavailable` is raised after it.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{stem}.csv"
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    try:
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
    except ImportError:
        pcsv = pq = None
    if pcsv is not None:
        arrow = _arrow_table(table)
        pcsv.write_csv(arrow, tmp, write_options=pcsv.WriteOptions(quoting_style="needed"))
    else:
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(table.names)
            w.writerows(zip(*(_csv_cells(table[c]) for c in table.names)))
    tmp.replace(csv_path)
    if not parquet:
        return csv_path, None
    if pq is None:
        raise ParquetUnavailable(f"{out / (stem + '.parquet')} not written: pyarrow is not installed; "
                                 f"install it with: {INSTALL_HINT}")
    pq_path = out / f"{stem}.parquet"
    tmp = pq_path.with_name(pq_path.name + ".tmp")
    pq.write_table(arrow, tmp)
    tmp.replace(pq_path)
    return csv_path, pq_path


def _from_arrow(tab) -> CycleTable:
    cols = {}
    for k in tab.column_names:
        col = tab.column(k)
        import pyarrow as pa

        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type) or pa.types.is_null(col.type) \
                or pa.types.is_boolean(col.type):
            arr = np.empty(len(col), dtype=object)
            arr[:] = col.to_pylist()
        elif k == "n":
            arr = col.to_numpy(zero_copy_only=False).astype(np.int64)
        elif pa.types.is_integer(col.type) and col.null_count == 0:
            arr = col.to_numpy(zero_copy_only=False)
        else:
            arr = col.cast(pa.float64()).to_numpy(zero_copy_only=False)
        cols[k] = arr
    return CycleTable(cols)


def read_cycle_table(path: str | Path) -> CycleTable:
    """Read ``cycles.csv`` or ``cycles.parquet`` back into a :class:`CycleTable`.

    Text columns (:data:`STRING_COLUMNS`: ``case``, ``sweep``, ``kind``, ...) stay text
    (a hash such as ``120e45678901`` is not a number).
    """
    p = Path(path)
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        return _from_arrow(pq.read_table(p))
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
    except ImportError:
        pcsv = None
    if pcsv is not None:
        with p.open(newline="") as fh:
            header = next(csv.reader(fh), [])
        types = {c: pa.string() for c in header if c in STRING_COLUMNS}
        return _from_arrow(pcsv.read_csv(p, convert_options=pcsv.ConvertOptions(column_types=types)))
    with p.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        data = list(zip(*reader)) if header else []
    cols = {}
    for k, vals in zip(header, data or [[] for _ in header]):
        if k in STRING_COLUMNS:
            arr = np.empty(len(vals), dtype=object)
            arr[:] = [v if v != "" else None for v in vals]
        else:
            try:
                arr = np.array([float(v) if v != "" else math.nan for v in vals], dtype=np.float64)
                if k == "n":
                    arr = arr.astype(np.int64)
            except ValueError:
                arr = np.empty(len(vals), dtype=object)
                arr[:] = [_parse(k, v) for v in vals]
        cols[k] = arr
    return CycleTable(cols)


def table_columns(rows: Iterable[dict[str, Any]]) -> list[str]:
    """Column order: case, sweep, status, error, then the others in order of first appearance."""
    cols: list[str] = list(_FIRST)
    seen = set(cols)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return repr(v)
    return str(v)


def _parquet_array(values: list[Any]):
    import pyarrow as pa

    vals = [None if isinstance(v, float) and math.isnan(v) else v for v in values]
    if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
        if any(isinstance(v, float) for v in vals):
            vals = [None if v is None else float(v) for v in vals]
        return pa.array(vals)
    if all(v is None or isinstance(v, bool) for v in vals):
        return pa.array(vals, type=pa.bool_())
    return pa.array([None if v is None else str(v) for v in vals], type=pa.string())


def write_tables(rows: list[dict[str, Any]], out_dir: str | Path, stem: str = "results",
                 parquet: bool = True) -> tuple[Path, Path | None]:
    """Write ``OUT/<stem>.csv`` and (``parquet``) ``OUT/<stem>.parquet``; returns both paths.

    The CSV is written first; without pyarrow :class:`ParquetUnavailable` is raised
    after it (its message says how to install pyarrow).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = table_columns(rows)
    csv_path = out / f"{stem}.csv"
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    tmp.replace(csv_path)
    if not parquet:
        return csv_path, None
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ParquetUnavailable(f"{out / (stem + '.parquet')} not written: pyarrow is not installed; "
                                 f"install it with: {INSTALL_HINT}") from exc
    table = pa.table({c: _parquet_array([r.get(c) for r in rows]) for c in cols})
    pq_path = out / f"{stem}.parquet"
    tmp = pq_path.with_name(pq_path.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(pq_path)
    return csv_path, pq_path


def _parse(col: str, s: str) -> Any:
    if s == "":
        return None
    if col in STRING_COLUMNS:
        return s
    if s in ("True", "False"):
        return s == "True"
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def read_results_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read a ``results.csv`` back: numbers as int/float, True/False as bool, empty as None."""
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        return [{k: _parse(k, v) for k, v in row.items()} for row in reader]
