"""Collection: one table row per case of a sweep directory.

:func:`collect` reads every ``SWEEP_DIR/cases/<hash>/`` and returns one row per case:

- ``case`` (the hash), ``sweep`` (the sweep's name), ``status`` (``finished``,
  ``failed``, ``incomplete`` -- interrupted, resumable -- or ``pending``), ``error``;
- the swept parameters under their dotted keys (``repulsion.sr``, ``system.seed``, ...);
- the derived groups of ``run.json`` (``stokes_number``, ``repulsion_force``, ...;
  computed from the configuration when the run never started);
- ``packing`` (``random seed k`` for the project's random packing, ``file NAME`` for a
  configuration file), ``n_particles``, ``volume_fraction`` and ``size_ratio`` (largest / smallest radius) of the
  case: from ``run.json``, or before the run from the file of ``[system] configuration``
  (a configuration file's case is not labelled with the defaults of the keys it replaces);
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

import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.sweep.cases import CASE_FILE, OUTCOME_FILE, inspect_case, status_files
from rheodem.sweep.tables import (CYCLE_ACTIVITY_COLUMNS, CYCLE_VALUE_COLUMNS, INSTALL_HINT, STRING_COLUMNS, CycleTable, ParquetUnavailable,
                                  read_cycle_table, read_results_csv, table_columns, write_cycle_tables,
                                  write_tables)

__all__ = ["collect", "collect_tables", "case_rows_analysis", "case_cycles", "ANALYSIS_FILE", "CYCLES_FILE",
           # the tables, defined in rheodem.sweep.tables (imported here: collect_tables returns them)
           "CycleTable", "write_tables", "read_results_csv", "table_columns", "write_cycle_tables",
           "read_cycle_table", "ParquetUnavailable", "STRING_COLUMNS", "CYCLE_VALUE_COLUMNS", "CYCLE_ACTIVITY_COLUMNS",
           "INSTALL_HINT"]

ANALYSIS_FILE = "analysis.json"
#: Per-case cache of the per-cycle viscosities (numpy ``.npz``), next to ``analysis.json``.
CYCLES_FILE = "cycles.npz"
_CYCLES_VERSION = 3
_DROP = {"path"}  # absolute path of the run: not portable; the case hash identifies it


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
        "eta_prime_<c>" for c in stokes, lubrication, contact, repulsion, attraction}`` and
        the :data:`CYCLE_ACTIVITY_COLUMNS` of ``activity.csv`` (float64, nan where the log
        lacks a contribution or the run an activity row), or None without ``stress.csv``.
    """
    from rheodem.analysis.cycles import CycleViscosity, read_stress_columns

    d = Path(case_dir)
    src = d / "stress.csv"
    try:
        st = src.stat()
    except OSError:
        return None
    try:
        sa = (d / "activity.csv").stat()
        act_key = [sa.st_size, sa.st_mtime_ns]
    except OSError:
        act_key = None
    key = json.dumps({"version": _CYCLES_VERSION, "stress.csv": [st.st_size, st.st_mtime_ns],
                      "activity.csv": act_key,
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
    out.update(_activity_columns(d, cv.n))
    tmp = d / (CYCLES_FILE + f".tmp{os.getpid()}")
    try:
        with tmp.open("wb") as fh:
            np.savez(fh, key=np.array(key), **out)
        tmp.replace(cache)
    except OSError:  # a read-only case directory still gives its cycles
        tmp.unlink(missing_ok=True)
    return out


def _activity_columns(case_dir: Path, n: np.ndarray) -> dict[str, np.ndarray]:
    """The :data:`CYCLE_ACTIVITY_COLUMNS` of ``activity.csv`` on the cycles ``n`` (nan where
    the run has no row: no file, or the last cycle's row not written yet)."""
    from rheodem.analysis.activity import NOT_RECORDED, read_activity

    out = {c: np.full(n.size, np.nan) for c in CYCLE_ACTIVITY_COLUMNS}
    a = read_activity(case_dir)
    if a is None or a["cycle"].size == 0:
        return out
    pos = {int(round(c)): k for k, c in enumerate(a["cycle"])}
    idx = np.array([pos.get(int(m), -1) for m in n], dtype=np.int64)
    ok = idx >= 0
    for c in CYCLE_ACTIVITY_COLUMNS:
        if c not in a:  # a file of an earlier version
            continue
        v = a[c][idx[ok]]
        out[c][ok] = np.where(v == NOT_RECORDED, np.nan, v)  # no per-step record (inertial runs)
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


def _system(meta: dict[str, Any] | None, config: dict[str, Any] | None) -> dict[str, Any]:
    """``n_particles``, ``volume_fraction`` and ``size_ratio`` (largest / smallest radius) of a case:
    from ``run.json`` once the run started, else from the configuration file of
    ``[system] configuration`` (not the defaults of the keys it replaces), else from ``[system]``."""
    system = (meta or {}).get("system")
    sysc = (config or {}).get("system") or {}
    conf = sysc.get("configuration")
    packing = (f"file {Path(conf).name}" if conf else
               f"random seed {sysc['seed']}" if sysc.get("seed") is not None else None)
    if isinstance(system, dict) and system.get("radii_species"):
        radii = [float(r) for r in system["radii_species"]]
        return {"n_particles": system.get("n_particles"), "volume_fraction": system.get("volume_fraction"),
                "size_ratio": max(radii) / min(radii), "packing": packing}
    out = _system_from_config(config, sysc)
    out["packing"] = packing
    return out


def _system_from_config(config: dict[str, Any] | None, sysc: dict[str, Any]) -> dict[str, Any]:
    if sysc.get("configuration"):
        from rheodem.model.system import initial_packing

        try:
            packing = initial_packing(config)
        except (OSError, ValueError, KeyError, TypeError):
            return {"n_particles": None, "volume_fraction": None, "size_ratio": None}
        radii = packing.radii
        return {"n_particles": int(radii.size), "volume_fraction": float(packing.volume_fraction),
                "size_ratio": float(radii.max() / radii.min())}
    return {"n_particles": sysc.get("n_particles"), "volume_fraction": sysc.get("volume_fraction"),
            "size_ratio": sysc.get("size_ratio")}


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
    # every sweep file's cases as that file last expanded here: an earlier expansion of the same
    # file (another code version's hashes) is left out, another file's cases (a subset) are not
    current = {h for hashes in status_files(status_doc).values() for h in hashes}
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
        row.update(_system(meta, config))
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
