"""Checkpoint generations: write new, fsync, rename, keep the previous one.

A run directory holds up to two checkpoint generations:

- ``checkpoint.npz`` -- the newest;
- ``checkpoint.prev.npz`` -- the one before it.

:meth:`CheckpointStore.save` writes the new generation to a temporary file in the
same directory, flushes and ``fsync``s it, hard-links the current newest to
``checkpoint.prev.npz`` (so that ``checkpoint.npz`` exists at every moment), renames
the temporary file over ``checkpoint.npz`` and ``fsync``s the directory. A newest
generation that is found damaged is *not* rotated into ``prev`` (the good previous
one is kept), so at no time are both generations broken by the store itself.

File format (version 2): an ``.npz`` (uncompressed zip of ``.npy`` members, read
with ``allow_pickle=False``) holding the caller's arrays plus

- ``__checkpoint__``: a manifest, UTF-8 JSON as a ``uint8`` array: ``format``
  (``"rheodem-checkpoint"``), ``version`` (2), ``generation`` (1, 2, ...),
  ``written`` (ISO-8601 UTC), ``config`` (the run's configuration, parsed from its
  canonical JSON) and ``config_sha256``, ``meta`` (the caller's JSON metadata), and
  per array its ``dtype``, ``shape``, ``nbytes`` and ``sha256`` of the raw bytes;
- ``__checkpoint_sha256__``: the SHA-256 of the manifest bytes.

A truncated, zeroed or overwritten file, a missing member, a checksum mismatch or
another run's configuration is detected on :meth:`CheckpointStore.load`, which
then falls back to the previous generation with a warning, or raises
:class:`CheckpointError` naming every damaged file and what to do.

Version 1 is the single ``checkpoint.npz`` written by :meth:`rheodem.model.state.State.save`
(arrays plus ``meta_<key>`` members, no checksum); it is read as a generation
(number 0) so that runs started before this module can be resumed.

Callers must hold the run directory's :class:`rheodem.storage.runlock.RunLock`.

(Over 500 lines, one concern: the checkpoint generations -- writing, verifying and choosing one.)
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from rheodem.storage.safeio import fsync_directory, guard_output, temporary_path

__all__ = ["CHECKPOINT_FILE", "PREVIOUS_FILE", "CHECKPOINT_FILES", "FORMAT", "FORMAT_VERSION",
           "CheckpointError", "CheckpointMissing", "CheckpointInfo", "LoadedCheckpoint", "CheckpointStore",
           "canonical_config_json"]

CHECKPOINT_FILE = "checkpoint.npz"
PREVIOUS_FILE = "checkpoint.prev.npz"
#: Generation files, newest first.
CHECKPOINT_FILES = (CHECKPOINT_FILE, PREVIOUS_FILE)
FORMAT = "rheodem-checkpoint"
FORMAT_VERSION = 2
_MANIFEST = "__checkpoint__"
_FATAL_LINK_ERRNOS = {errno.ENOSPC, errno.EROFS, getattr(errno, "EDQUOT", errno.ENOSPC)}
_MANIFEST_SHA = "__checkpoint_sha256__"
_RESTART_HINT = ("the run cannot be continued from it: remove the run directory (or rerun without --resume "
                 "into another --out) to start the run again")


class CheckpointError(RuntimeError):
    """No checkpoint of the run directory can be used.

    Attributes:
        run_dir: the run directory.
        problems: file -> what is wrong with it (``"missing"``, ``"damaged: ..."``,
            ``"of a different configuration"``), newest first.
    """

    def __init__(self, run_dir: Path, problems: dict[Path, str], hint: str = _RESTART_HINT):
        self.run_dir = Path(run_dir)
        self.problems = dict(problems)
        self.hint = hint
        lines = "\n".join(f"  {p}: {why}" for p, why in self.problems.items())
        super().__init__(f"no usable checkpoint in {self.run_dir}:\n{lines}\n{hint}")

    def __reduce__(self):
        return (type(self), (self.run_dir, self.problems, self.hint))


class CheckpointMissing(CheckpointError):
    """The run directory holds no checkpoint file at all."""


@dataclass(frozen=True)
class CheckpointInfo:
    """What a generation file says about itself (manifest only, arrays not verified).

    Attributes:
        path: the file; generation: 1, 2, ... (0: a version-1 file of ``State.save``).
        version: file format version; written: ISO time (None for version 1).
        step, time: the ``step`` and ``time`` arrays or meta entries, if present.
        meta: the caller's metadata.
    """

    path: Path
    generation: int
    version: int
    written: str | None
    step: int | None
    time: float | None
    meta: dict[str, Any]


@dataclass
class LoadedCheckpoint:
    """A verified checkpoint generation.

    Attributes:
        arrays: name -> array, as given to :meth:`CheckpointStore.save` (scalars are 0-d).
        meta: the caller's metadata.
        path: the file it came from; generation: its number (0: version-1 file).
        version: file format version; written: ISO time (None for version 1).
        config_json: canonical JSON of the configuration stored in it (None if absent).
        warnings: what was wrong with newer generations (after a fallback), and notes
            (a version-1 file without configuration).
        fell_back: a newer generation was unusable and an older one was loaded.
    """

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]
    path: Path
    generation: int
    version: int
    written: str | None = None
    config_json: str | None = None
    warnings: list[str] = field(default_factory=list)
    fell_back: bool = False


class _Unusable(Exception):
    """A generation file that cannot be used (damaged, foreign, wrong config)."""


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"checkpoint meta: not JSON serialisable: {type(o).__name__}")


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def canonical_config_json(config: Any) -> str:
    """Canonical JSON text of a configuration (or of JSON text): sorted keys, no spaces.

    Two configurations compare equal exactly when their canonical texts do, however
    they were formatted (``json.dumps(cfg, indent=2)`` and ``json.dumps(cfg)`` agree).
    """
    if isinstance(config, (str, bytes)):
        config = json.loads(config)
    return json.dumps(_clean(config), sort_keys=True, separators=(",", ":"), default=_json_default,
                      allow_nan=False)


def _sha256(data: bytes | memoryview) -> str:
    return hashlib.sha256(data).hexdigest()


def _array_bytes(a: np.ndarray) -> memoryview:
    a = np.ascontiguousarray(a)
    if a.size == 0:  # memoryview cannot cast a view with a zero in its shape
        return memoryview(b"")
    return memoryview(a).cast("B")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class CheckpointStore:
    """The checkpoint generations of one run directory.

    Args:
        run_dir: the run directory.
        config_json: the run's configuration as JSON text (any formatting); stored in
            every generation and checked on :meth:`load` unless ``load`` is given another.

    Example::

        store = CheckpointStore(run_dir, config_json=json.dumps(cfg))
        store.save({"position": pos, "step": np.asarray(step)}, {"rows": 120})
        ck = store.load()          # newest good generation, or CheckpointError
        for w in ck.warnings:      # a fallback to checkpoint.prev.npz
            print("warning:", w)
    """

    def __init__(self, run_dir: str | Path, config_json: str | None = None):
        self.run_dir = Path(run_dir)
        self.config_json = None if config_json is None else canonical_config_json(config_json)
        self.newest = self.run_dir / CHECKPOINT_FILE
        self.previous = self.run_dir / PREVIOUS_FILE
        self._generation: int | None = None
        self._good_stat: tuple[int, int, int] | None = None  # (inode, size, mtime_ns) of a verified newest

    # ------------------------------------------------------------------ queries
    @property
    def paths(self) -> tuple[Path, Path]:
        """``(checkpoint.npz, checkpoint.prev.npz)``."""
        return (self.newest, self.previous)

    def exists(self) -> bool:
        """True if any generation file is present (readable or not)."""
        return any(p.exists() for p in self.paths)

    def peek(self) -> CheckpointInfo | None:
        """The manifest of the newest generation that opens (arrays not verified), or None.

        Cheap: reads the manifest (or, for version 1, the ``step``/``time`` arrays)
        only. For ``rheodem info`` and sweeps; :meth:`load` is what verifies.
        """
        for path in self.paths:
            try:
                return self._info(path)
            except Exception:  # noqa: BLE001 -- any damage: try the older generation
                continue
        return None

    def _info(self, path: Path) -> CheckpointInfo:
        with np.load(path, allow_pickle=False) as data:  # a bare .npy has no __enter__: caught by peek
            if _MANIFEST in data.files:
                man = json.loads(bytes(data[_MANIFEST]).decode("utf-8"))
                meta = man.get("meta") or {}
                step = meta.get("step")
                t = meta.get("time")
                if step is None and "step" in data.files:
                    step = data["step"][()]
                if t is None and "time" in data.files:
                    t = data["time"][()]
                return CheckpointInfo(path, int(man["generation"]), int(man["version"]), man.get("written"),
                                      None if step is None else int(step), None if t is None else float(t),
                                      meta)
            meta = {k[5:]: data[k][()] for k in data.files if k.startswith("meta_")}
            step = int(data["step"][()]) if "step" in data.files else None
            t = float(data["time"][()]) if "time" in data.files else None
            return CheckpointInfo(path, 0, 1, None, step, t, {k: _plain(v) for k, v in meta.items()})

    # ------------------------------------------------------------------ load
    def load(self, expected_config_json: str | None = None) -> LoadedCheckpoint:
        """Load the newest usable generation, verified.

        Tries ``checkpoint.npz``, then ``checkpoint.prev.npz``. A generation is
        unusable when it is missing, does not open as an ``.npz``, lacks a member,
        fails a checksum, is not a rheodem checkpoint, or holds another configuration
        than ``expected_config_json`` (default: the store's ``config_json``; None on
        both: not checked). Falling back adds a warning to the result.

        Raises:
            CheckpointMissing: no generation file exists.
            CheckpointError: every generation is unusable; the message names each
                file, what is wrong with it, and what to do.
        """
        expected = expected_config_json if expected_config_json is not None else self.config_json
        expected = None if expected is None else canonical_config_json(expected)
        problems: dict[Path, str] = {}
        for path in self.paths:
            if not path.exists():
                problems[path] = "missing"
                continue
            try:
                ck = self._read(path, expected)
            except _Unusable as exc:
                problems[path] = str(exc)
                continue
            ck.warnings = [f"{p.name} {why}; resuming from {path.name} (generation {ck.generation}"
                           f"{', written ' + ck.written if ck.written else ''}) instead"
                           for p, why in problems.items() if why != "missing" or p == self.newest] + ck.warnings
            ck.fell_back = path != self.newest
            self._generation = max(ck.generation, self._generation or 0)
            if path == self.newest:
                self._good_stat = _stat_key(path)
            return ck
        if all(why == "missing" for why in problems.values()):
            raise CheckpointMissing(self.run_dir, problems,
                                    "nothing to resume from: run without --resume to start the run")
        raise CheckpointError(self.run_dir, problems)

    def _read(self, path: Path, expected: str | None) -> LoadedCheckpoint:
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 -- zip/npy damage comes in many types
            raise _Unusable(f"damaged (does not open: {_describe(exc)})") from None
        if not hasattr(data, "files"):
            raise _Unusable("is not a checkpoint (a single .npy array, not an .npz archive)")
        try:
            if _MANIFEST in data.files:
                return self._read_v2(path, data, expected)
            return self._read_v1(path, data, expected)
        except _Unusable:
            raise
        except Exception as exc:  # noqa: BLE001
            raise _Unusable(f"damaged ({_describe(exc)})") from None
        finally:
            data.close()

    def _read_v2(self, path: Path, data: Any, expected: str | None) -> LoadedCheckpoint:
        raw = bytes(np.asarray(data[_MANIFEST], dtype=np.uint8))
        if _MANIFEST_SHA not in data.files:
            raise _Unusable("damaged (manifest checksum missing)")
        if bytes(np.asarray(data[_MANIFEST_SHA], dtype=np.uint8)).decode("ascii") != _sha256(raw):
            raise _Unusable("damaged (manifest checksum mismatch)")
        man = json.loads(raw.decode("utf-8"))
        if man.get("format") != FORMAT:
            raise _Unusable(f"is not a rheodem checkpoint (format {man.get('format')!r})")
        if int(man.get("version", 0)) > FORMAT_VERSION:
            raise _Unusable(f"was written by a newer rheodem (checkpoint format {man.get('version')}, "
                            f"this version reads up to {FORMAT_VERSION})")
        config_json = None if man.get("config") is None else canonical_config_json(man["config"])
        if expected is not None and config_json is not None and config_json != expected:
            raise _Unusable("holds a run of a different configuration")
        arrays: dict[str, np.ndarray] = {}
        listed = man.get("arrays") or {}
        for name, spec in listed.items():
            if name not in data.files:
                raise _Unusable(f"damaged (array {name!r} missing)")
            a = data[name]
            if str(a.dtype) != spec["dtype"] or list(a.shape) != list(spec["shape"]):
                raise _Unusable(f"damaged (array {name!r} has dtype {a.dtype} shape {a.shape}, "
                                f"manifest says {spec['dtype']} {tuple(spec['shape'])})")
            if _sha256(_array_bytes(a)) != spec["sha256"]:
                raise _Unusable(f"damaged (checksum mismatch in array {name!r})")
            arrays[name] = a
        extra = set(data.files) - set(listed) - {_MANIFEST, _MANIFEST_SHA}
        if extra:
            raise _Unusable(f"damaged (unlisted members {sorted(extra)})")
        return LoadedCheckpoint(arrays=arrays, meta=man.get("meta") or {}, path=path,
                                generation=int(man["generation"]), version=int(man["version"]),
                                written=man.get("written"), config_json=config_json)

    def _read_v1(self, path: Path, data: Any, expected: str | None) -> LoadedCheckpoint:
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {}
        for k in data.files:
            v = data[k]  # reading every member checks each zip CRC
            if k.startswith("meta_"):
                meta[k[5:]] = _plain(v[()])
            else:
                arrays[k] = v
        if "step" not in arrays or "position" not in arrays:
            raise _Unusable("is not a rheodem checkpoint (no 'step' or 'position' array)")
        config_json = None
        header = meta.get("run_json")
        if isinstance(header, str):
            try:
                cfg = json.loads(header).get("config")
            except ValueError:
                raise _Unusable("damaged (its run_json metadata is not JSON)") from None
            config_json = None if cfg is None else canonical_config_json(cfg)
        if expected is not None and config_json is not None and config_json != expected:
            raise _Unusable("holds a run of a different configuration")
        warnings = [] if config_json is not None or expected is None else [
            f"{path.name} (written by an older rheodem) records no configuration: not checked"]
        return LoadedCheckpoint(arrays=arrays, meta=meta, path=path, generation=0, version=1,
                                config_json=config_json, warnings=warnings)

    # ------------------------------------------------------------------ save
    def save(self, arrays: Mapping[str, Any], meta: Mapping[str, Any] | None = None, *,
             config_json: str | None = None) -> Path:
        """Write a new generation; the current newest becomes ``checkpoint.prev.npz``.

        Args:
            arrays: name -> array (or scalar). Names must not start with ``__``; object
                arrays are refused (files are read with ``allow_pickle=False``).
            meta: JSON-serialisable metadata (numpy scalars allowed), returned by :meth:`load`.
                ``step`` and ``time`` entries are shown by :meth:`peek`.
            config_json: the configuration to store (default: the store's).

        Returns:
            The path of the new generation (``checkpoint.npz``).

        Raises:
            OutputError: disk full, read-only or no permission; the existing
                generations are untouched (the temporary file is removed).
            TypeError, ValueError: bad array names or contents.
        """
        members: dict[str, np.ndarray] = {}
        listed: dict[str, dict[str, Any]] = {}
        for name, value in arrays.items():
            if not isinstance(name, str) or not name or name.startswith("__") or "/" in name:
                raise ValueError(f"checkpoint: bad array name {name!r}")
            a = np.asarray(value)
            if a.dtype.hasobject:
                raise TypeError(f"checkpoint: array {name!r} has dtype object (not storable without pickle)")
            members[name] = a
            listed[name] = {"dtype": str(a.dtype), "shape": list(a.shape), "nbytes": int(a.nbytes),
                            "sha256": _sha256(_array_bytes(a))}
        cfg_text = config_json if config_json is not None else self.config_json
        cfg = None if cfg_text is None else json.loads(canonical_config_json(cfg_text))
        generation = self._next_generation()
        manifest = {"format": FORMAT, "version": FORMAT_VERSION, "generation": generation, "written": _now(),
                    "config": cfg, "config_sha256": None if cfg is None else _sha256(
                        canonical_config_json(cfg).encode()),
                    "meta": _clean(dict(meta or {})), "arrays": listed}
        raw = json.dumps(manifest, sort_keys=True, default=_json_default, allow_nan=False).encode("utf-8")
        members[_MANIFEST] = np.frombuffer(raw, dtype=np.uint8)
        members[_MANIFEST_SHA] = np.frombuffer(_sha256(raw).encode("ascii"), dtype=np.uint8)

        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._remove_leftovers()
        tmp = temporary_path(self.newest)
        try:
            with guard_output(tmp):
                with open(tmp, "xb") as fh:
                    np.savez(fh, **members)
                    fh.flush()
                    os.fsync(fh.fileno())
            with guard_output(self.newest):
                self._rotate()
                os.replace(tmp, self.newest)
        except BaseException:
            _unlink_quietly(tmp)
            raise
        fsync_directory(self.run_dir)
        self._generation = generation
        self._good_stat = _stat_key(self.newest)
        return self.newest

    def _next_generation(self) -> int:
        if self._generation is None:
            info = self.peek()
            self._generation = info.generation if info is not None else 0
        return self._generation + 1

    def _newest_is_good(self) -> bool:
        if not self.newest.exists():
            return False
        if self._good_stat is not None and _stat_key(self.newest) == self._good_stat:
            return True
        try:
            self._read(self.newest, None)
        except _Unusable:
            return False
        return True

    def _rotate(self) -> None:
        """Make the current newest the previous generation, if it is good (else keep prev)."""
        if not self._newest_is_good():
            return
        link = temporary_path(self.previous)
        try:
            os.link(self.newest, link)
        except OSError as exc:
            if exc.errno in _FATAL_LINK_ERRNOS:
                raise
            # no hard links here (EPERM on vfat, ENOTSUP/EXDEV on some network/FUSE file systems):
            # rename, leaving a short window without checkpoint.npz (load() then uses checkpoint.prev.npz)
            os.replace(self.newest, self.previous)
            return
        try:
            os.replace(link, self.previous)
        except BaseException:
            _unlink_quietly(link)
            raise

    def _remove_leftovers(self) -> None:
        """Remove temporary files of interrupted saves (the caller holds the run lock)."""
        for pattern in (f"{CHECKPOINT_FILE}.tmp*", f"{PREVIOUS_FILE}.tmp*"):
            for p in self.run_dir.glob(pattern):
                _unlink_quietly(p)


def _stat_key(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def _unlink_quietly(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def _plain(v: Any) -> Any:
    """numpy scalar / 0-d array -> Python value (str, int, float, bool), else unchanged."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v[()]
    if isinstance(v, np.generic):
        return v.item()
    return v
