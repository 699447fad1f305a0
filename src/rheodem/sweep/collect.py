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
from pathlib import Path
from typing import Any, Iterable

from rheodem.sweep.execute import CASE_FILE, OUTCOME_FILE, inspect_case

__all__ = ["collect", "write_tables", "read_results_csv", "table_columns", "case_rows_analysis",
           "ParquetUnavailable", "ANALYSIS_FILE", "STRING_COLUMNS", "INSTALL_HINT"]

ANALYSIS_FILE = "analysis.json"
#: Columns that are always text (a hash such as ``120e45678901`` must not become a number).
STRING_COLUMNS = frozenset({"case", "sweep", "status", "error", "flow", "warnings", "analysis_error",
                            "msd_lag_unit", "msd_dims", "gap_histogram.edges", "gap_histogram.counts"})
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
    from rheodem.groups import derived_groups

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
        refresh: recompute every analysis, ignoring the ``analysis.json`` caches.
        progress: print one line per analysed case on stderr.

    Raises:
        FileNotFoundError: ``sweep_dir`` has no ``cases`` folder.
    """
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
    for k, (_, name, d, case) in enumerate(entries):
        config = case.get("config")
        row: dict[str, Any] = {"case": name, "sweep": case.get("sweep") or status_doc.get("sweep") or root.name}
        row["status"] = _status(d, config)
        row["error"] = _error(d) if row["status"] == "failed" else None
        row.update(case.get("params") or {})
        row.update(_groups(d, config))
        if row["status"] == "finished":
            if progress:
                print(f"collect: analysing {k + 1}/{len(entries)} {name}", file=sys.stderr, flush=True)
            try:
                row.update(_flatten(case_rows_analysis(d, settings, refresh=refresh)))
            except Exception as exc:  # a broken run must not stop the table
                row["analysis_error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
    return rows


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
