"""The case directories of a sweep: their files, preparation and state.

Layout (see docs/SWEEPS.md)::

    SWEEP_DIR/
      sweep.json                 status of the last sweep run: counts, one entry per case
      cases/<hash>/case.json     the case: identity, swept parameters, resolved configuration
      cases/<hash>/outcome.json  what the last attempt did: status, action, error, times
      cases/<hash>/run.json ...  the run directory of the case (docs/OUTPUTS.md)

``<hash>`` is the case identity (:mod:`rheodem.sweep.identity`). :func:`prepare_case` writes
``case.json``; :func:`inspect_case` says what a directory holds (finished, resumable, failed,
a conflicting run, new); running the cases is :mod:`rheodem.sweep.execute`.
"""

from __future__ import annotations

import json
import os
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rheodem.storage.checkpoint import CHECKPOINT_FILES, CheckpointStore
from rheodem.storage.runlock import lock_status
from rheodem.sweep.identity import recorded_matches
from rheodem.sweep.spec import Case, SweepError, SweepSpec, canonical_json

__all__ = ["CASE_FILE", "OUTCOME_FILE", "STATUS_FILE", "RUN_FILES", "case_directory", "prepare_case",
           "inspect_case", "status_files"]

CASE_FILE = "case.json"
OUTCOME_FILE = "outcome.json"
STATUS_FILE = "sweep.json"
#: Files of a run directory, removed before a failed case is started again.
RUN_FILES = ("run.json", "run.json.tmp", "stress.csv", "stress_tensors.csv", "trajectory.gsd",
             *CHECKPOINT_FILES, "error.txt", "trajectory.damaged.gsd")
#: Leftover temporaries of interrupted writes, removed with RUN_FILES.
_RUN_TEMPORARIES = ("run.json.tmp*", "checkpoint*.npz.tmp*", "stress*.csv.tmp*", "trajectory*.gsd.tmp*",
                    "trajectory.damaged-*.gsd")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2, allow_nan=False, default=str) + "\n")
    tmp.replace(path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def status_files(doc: dict[str, Any]) -> dict[str, list[str]]:
    """The ``files`` record of a sweep.json document: sweep file -> its case hashes as that file
    last expanded in this directory (:mod:`rheodem.sweep.execute` keeps it, ``collect`` reads it).

    A document written before the record existed stands for its own sweep file's cases (the
    last run's); no document, or one without cases, gives {}."""
    files = doc.get("files")
    if isinstance(files, dict):
        return {str(k): [str(h) for h in v] for k, v in files.items() if isinstance(v, list)}
    hashes = [str(c["hash"]) for c in doc.get("cases", []) if isinstance(c, dict) and c.get("hash")]
    return {str(doc.get("sweep_file") or doc.get("sweep") or "?"): hashes} if hashes else {}


def case_directory(sweep_dir: str | Path, case_hash: str) -> Path:
    """``SWEEP_DIR/cases/<hash>``."""
    return Path(sweep_dir) / "cases" / case_hash


def prepare_case(sweep_dir: str | Path, case: Case, spec: SweepSpec | None = None) -> Path:
    """Create the case directory and write ``case.json``; returns the directory.

    Raises:
        SweepError: the directory already holds a different case (impossible unless files
            were edited or moved by hand).
    """
    d = case_directory(sweep_dir, case.hash)
    d.mkdir(parents=True, exist_ok=True)
    path = d / CASE_FILE
    old = _read_json(path)
    if old is not None and ("identity" in old and canonical_json(old["identity"]) != canonical_json(case.identity)
                            or "identity" not in old
                            and not recorded_matches(old.get("config"), case.config, case.identity)):
        raise SweepError(f"{d}: holds a case of a different configuration; refusing to mix results")
    doc = {
        "hash": case.hash,
        "index": case.index,
        "params": case.params,
        "identity": case.identity,
        "legacy_hash": (old or {}).get("legacy_hash"),
        "config": case.config,
        "sweep": None if spec is None else spec.name,
        "sweep_file": None if spec is None else str(spec.path),
        "base": None if spec is None else str(spec.base_path),
        "created": (old or {}).get("created") or _now(),
    }
    _write_json(path, doc)
    return d


def inspect_case(case_dir: str | Path, config: dict[str, Any] | None = None, *, check_lock: bool = False,
                 identity: dict[str, Any] | None = None) -> str:
    """State of a case directory.

    Args:
        case_dir: the case directory.
        config: the case's resolved configuration (None: not compared). The run of
            ``run.json`` is the case's when its configuration matches
            (:func:`rheodem.sweep.identity.recorded_matches`, with the user-set keys of
            ``case.json``: a run of an older version lacks only keys added since).
        check_lock: also report ``"running"`` when a live process holds its ``run.lock``.
        identity: the case's user-set keys (default: from its ``case.json``).

    Returns:
        ``"finished"``, ``"running"`` (only with ``check_lock``), ``"resume"`` (has a
        checkpoint), ``"failed"``, ``"conflict"`` (``run.json`` holds a different
        configuration than ``config``) or ``"new"``. A run that failed because its
        output could not be written (disk full, read-only: ``"resumable": true`` in
        ``run.json`` or ``outcome.json``) and has a checkpoint is ``"resume"``.
    """
    d = Path(case_dir)
    meta = _read_json(d / "run.json")
    if meta is not None and config is not None and not recorded_matches(
            meta.get("config"), config, identity or (_read_json(d / CASE_FILE) or {}).get("identity")):
        return "conflict"
    if meta is not None and meta.get("status") == "finished":
        return "finished"
    if check_lock and lock_status(d).running:
        return "running"
    outcome = _read_json(d / OUTCOME_FILE)
    has_checkpoint = CheckpointStore(d).exists()
    resumable = has_checkpoint and bool((meta or {}).get("resumable") or (outcome or {}).get("resumable"))
    # a case whose worker was lost (killed, preempted) is not a failure of the case: resume it
    if (outcome is not None and outcome.get("status") == "failed" and outcome.get("action") != "lost"
            and not resumable):
        return "failed"
    if meta is not None and meta.get("status") == "failed" and not resumable:
        return "failed"
    if meta is not None and has_checkpoint:
        return "resume"
    return "new"


def _error_of(case_dir: Path) -> str | None:
    """The recorded error of a failed case (outcome.json, else run.json)."""
    for name in (OUTCOME_FILE, "run.json"):
        doc = _read_json(case_dir / name)
        if doc and doc.get("error"):
            return str(doc["error"])
    return None


def _remove_run_files(d: Path) -> None:
    for name in RUN_FILES:
        (d / name).unlink(missing_ok=True)
    for pattern in _RUN_TEMPORARIES:
        for p in d.glob(pattern):
            p.unlink(missing_ok=True)
