"""Checkpoint generations: round trip, fallback on every kind of damage, errors, legacy files, full disk."""

from __future__ import annotations

import errno
import json
import os

import numpy as np
import pytest

from rheodem.storage.checkpoint import (CHECKPOINT_FILE, PREVIOUS_FILE, CheckpointError, CheckpointMissing, CheckpointStore,
                                canonical_config_json)
from rheodem.storage.safeio import OutputError

CFG = {"system": {"n_particles": 40, "seed": 1}, "flow": {"type": "steady", "shear_rate": 0.01}}
OTHER = {"system": {"n_particles": 40, "seed": 2}, "flow": {"type": "steady", "shear_rate": 0.01}}
MARK = 7.123456789  # a distinctive value whose bytes are easy to find in the file


def _state(k: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(k)
    return {"position": rng.random((50, 3)), "pair_i": np.arange(10, dtype=np.int32),
            "frictional": (rng.random(10) > 0.5).astype(np.int8), "step": np.asarray(100 * k),
            "time": np.asarray(0.5 * k), "marker": np.full(64, MARK + k)}


def _save(store: CheckpointStore, k: int):
    return store.save(_state(k), {"step": 100 * k, "time": 0.5 * k, "rows": 10 * k})


def _assert_state(arrays, k):
    ref = _state(k)
    assert set(arrays) == set(ref)
    for name, a in ref.items():
        assert arrays[name].dtype == a.dtype and arrays[name].shape == a.shape
        np.testing.assert_array_equal(arrays[name], a)


@pytest.fixture()
def store(tmp_path):
    return CheckpointStore(tmp_path / "run", config_json=json.dumps(CFG, indent=2))


def test_round_trip_keeps_arrays_meta_and_numbers_generations(store):
    assert not store.exists() and store.peek() is None
    for k in (1, 2, 3):
        assert _save(store, k) == store.newest
    ck = store.load()
    _assert_state(ck.arrays, 3)
    assert ck.meta == {"step": 300, "time": 1.5, "rows": 30}
    assert ck.generation == 3 and ck.version == 2 and ck.path.name == CHECKPOINT_FILE and not ck.warnings
    assert not ck.fell_back
    assert ck.config_json == canonical_config_json(CFG)
    # the previous generation is the one before, intact
    prev = CheckpointStore(store.run_dir)._read(store.previous, None)
    assert prev.generation == 2
    _assert_state(prev.arrays, 2)
    # a fresh store object continues the numbering
    again = CheckpointStore(store.run_dir, json.dumps(CFG))
    info = again.peek()
    assert info.generation == 3 and info.step == 300 and info.time == 1.5 and info.written
    _save(again, 4)
    assert again.load().generation == 4
    assert sorted(p.name for p in store.run_dir.iterdir()) == [CHECKPOINT_FILE, PREVIOUS_FILE]  # no temporaries


def _truncate_half(p):
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def _truncate_zero(p):
    p.write_bytes(b"")


def _truncate_last_byte(p):
    data = p.read_bytes()
    p.write_bytes(data[:-1])


def _zero_fill(p):
    p.write_bytes(b"\0" * p.stat().st_size)


def _random_start(p):
    data = bytearray(p.read_bytes())
    data[:64] = np.random.default_rng(0).bytes(64)
    p.write_bytes(bytes(data))


def _random_everywhere(p):
    data = bytearray(p.read_bytes())
    rng = np.random.default_rng(1)
    for off in rng.integers(0, len(data), 40):
        data[off] ^= 0xFF
    p.write_bytes(bytes(data))


def _flip_one_array_byte(p):
    """One byte inside an array's payload: the zip still opens, only a checksum can tell."""
    data = bytearray(p.read_bytes())
    off = max(bytes(data).find(np.asarray(MARK + k).tobytes()) for k in range(1, 10))
    assert off > 0
    data[off + 3] ^= 0x01
    p.write_bytes(bytes(data))


def _flip_manifest_digit(p):
    data = bytearray(p.read_bytes())
    off = bytes(data).find(b'"rows": ')
    assert off > 0
    data[off + 8] = ord("7") if data[off + 8] != ord("7") else ord("8")
    p.write_bytes(bytes(data))


def _foreign_npz(p):
    with open(p, "wb") as fh:
        np.savez(fh, something=np.arange(5))


def _bare_npy(p):
    with open(p, "wb") as fh:
        np.save(fh, np.arange(5))


def _pickled_object(p):
    with open(p, "wb") as fh:
        np.savez(fh, position=np.array([{"evil": 1}], dtype=object), step=np.asarray(1))


def _other_config(p):
    CheckpointStore(p.parent / "elsewhere", json.dumps(OTHER)).save(_state(9), {})
    os.replace(p.parent / "elsewhere" / CHECKPOINT_FILE, p)


DAMAGE = {
    "truncated to half": (_truncate_half, "damaged"),
    "truncated to zero bytes": (_truncate_zero, "damaged"),
    "last byte cut": (_truncate_last_byte, "damaged"),
    "zero-filled": (_zero_fill, "damaged"),
    "random bytes at the start": (_random_start, "damaged"),
    "bits flipped everywhere": (_random_everywhere, "damaged"),
    "one array byte flipped": (_flip_one_array_byte, "damaged"),  # the zip CRC-32 of the member
    "manifest edited": (_flip_manifest_digit, "damaged"),
    "another program's npz": (_foreign_npz, "not a rheodem checkpoint"),
    "a bare .npy": (_bare_npy, "not a checkpoint"),
    "pickled objects": (_pickled_object, "damaged"),
    "another configuration": (_other_config, "different configuration"),
}


@pytest.mark.parametrize("how", list(DAMAGE))
def test_damaged_newest_falls_back_to_the_previous_with_a_warning(store, how):
    for k in (1, 2, 3):
        _save(store, k)
    damage, reason = DAMAGE[how]
    damage(store.newest)
    ck = CheckpointStore(store.run_dir, json.dumps(CFG)).load()
    assert ck.path.name == PREVIOUS_FILE and ck.generation == 2 and ck.fell_back
    _assert_state(ck.arrays, 2)
    assert len(ck.warnings) == 1 and CHECKPOINT_FILE in ck.warnings[0] and reason in ck.warnings[0]
    assert "resuming from checkpoint.prev.npz" in ck.warnings[0]


@pytest.mark.parametrize("how", ["truncated to half", "zero-filled", "one array byte flipped", "another configuration"])
def test_both_generations_unusable_names_each_file_and_what_to_do(store, how):
    for k in (1, 2):
        _save(store, k)
    damage, reason = DAMAGE[how]
    damage(store.newest)
    _random_start(store.previous)
    with pytest.raises(CheckpointError) as info:
        CheckpointStore(store.run_dir, json.dumps(CFG)).load()
    err = info.value
    assert not isinstance(err, CheckpointMissing)
    msg = str(err)
    assert str(store.newest) in msg and str(store.previous) in msg and reason in msg
    assert "remove the run directory" in msg and "without --resume" in msg
    assert set(err.problems) == {store.newest, store.previous}


def test_array_checksums_catch_what_the_zip_does_not(store, monkeypatch):
    """A generation whose arrays do not match the manifest (consistent zip, wrong data)."""
    import rheodem.storage.checkpoint as ckmod

    for k in (1, 2):
        _save(store, k)
    real = ckmod._array_bytes
    monkeypatch.setattr(ckmod, "_array_bytes", lambda a: real(a + 1 if a.dtype == np.float64 and a.ndim else a))
    _save(store, 3)  # checksums of other data than what is stored
    monkeypatch.setattr(ckmod, "_array_bytes", real)
    ck = CheckpointStore(store.run_dir).load()
    assert ck.generation == 2 and "checksum mismatch in array" in ck.warnings[0]


def test_no_checkpoint_at_all_is_its_own_error(store):
    with pytest.raises(CheckpointMissing, match="run without --resume"):
        store.load()


def test_a_missing_newest_uses_the_previous(store):
    for k in (1, 2):
        _save(store, k)
    store.newest.unlink()  # a crash in the rename window of a file system without hard links
    ck = CheckpointStore(store.run_dir).load()
    assert ck.generation == 1 and ck.fell_back and "checkpoint.npz missing" in ck.warnings[0]


def test_config_is_checked_only_when_known(store):
    _save(store, 1)
    assert CheckpointStore(store.run_dir).load().generation == 1  # nothing to compare with
    # formatting does not matter, content does
    assert CheckpointStore(store.run_dir).load(json.dumps(CFG, sort_keys=False, indent=4)).generation == 1
    with pytest.raises(CheckpointError, match="different configuration"):
        CheckpointStore(store.run_dir).load(json.dumps(OTHER))


def test_saving_after_a_fallback_keeps_the_good_previous_generation(store):
    for k in (1, 2):
        _save(store, k)
    _zero_fill(store.newest)
    s2 = CheckpointStore(store.run_dir, json.dumps(CFG))
    ck = s2.load()
    assert ck.generation == 1
    _save(s2, 5)  # must not rotate the zeroed file into checkpoint.prev.npz
    assert s2.load().generation == 2
    prev = s2._read(store.previous, None)
    assert prev.generation == 1
    _assert_state(prev.arrays, 1)


def test_newest_damaged_by_someone_else_is_not_rotated_even_with_a_warm_store(store):
    for k in (1, 2):
        _save(store, k)
    _truncate_half(store.newest)  # bit rot after our own save: the recorded stat no longer matches
    _save(store, 3)
    assert store._read(store.previous, None).generation == 1


def test_full_disk_during_save_leaves_both_generations_untouched(store, monkeypatch):
    for k in (1, 2):
        _save(store, k)
    before = {p.name: p.read_bytes() for p in store.paths}
    real = np.savez

    def full(fh, **arrays):
        real(fh, **arrays)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    with pytest.raises(OutputError) as info:
        _save(store, 3)
    assert "no space left" in str(info.value) and "checkpoint.npz" in str(info.value)
    assert "--resume" in str(info.value)
    monkeypatch.setattr(np, "savez", real)
    assert {p.name: p.read_bytes() for p in store.paths} == before
    assert sorted(p.name for p in store.run_dir.iterdir()) == [CHECKPOINT_FILE, PREVIOUS_FILE]
    assert CheckpointStore(store.run_dir).load().generation == 2


def test_read_only_rotation_failure_is_an_output_error(store, monkeypatch):
    _save(store, 1)
    before = store.newest.read_bytes()

    def ro(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(os, "replace", ro)
    with pytest.raises(OutputError, match="read-only"):
        _save(store, 2)
    monkeypatch.undo()
    assert store.newest.read_bytes() == before
    assert not list(store.run_dir.glob("*.tmp*"))


def test_without_hard_links_the_rotation_renames(store, monkeypatch):
    _save(store, 1)

    def no_link(*a, **k):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    _save(store, 2)
    assert store.load().generation == 2 and store._read(store.previous, None).generation == 1


def test_bad_arrays_are_refused(store):
    with pytest.raises(TypeError, match="object"):
        store.save({"x": np.array([object()])}, {})
    with pytest.raises(ValueError, match="bad array name"):
        store.save({"__checkpoint__": np.zeros(1)}, {})
    assert not store.exists()


# ---------------------------------------------------------------------- legacy files (State.save)
def _legacy(path, cfg, step=700):
    """A checkpoint as rheodem.model.state.State.save writes it (format version 1)."""
    arrays = {"step": np.asarray(step), "position": np.ones((4, 3)), "time": np.asarray(0.0),
              "meta_run_json": np.asarray(json.dumps({"config": cfg, "seed": 1}))}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def test_legacy_single_checkpoint_is_read_as_a_generation(store):
    _legacy(store.newest, CFG)
    ck = store.load()
    assert ck.version == 1 and ck.generation == 0 and int(ck.arrays["step"]) == 700
    assert json.loads(ck.meta["run_json"])["seed"] == 1 and not ck.warnings
    assert store.peek().step == 700
    with pytest.raises(CheckpointError, match="different configuration"):
        store.load(json.dumps(OTHER))
    _save(store, 1)  # the first new generation after a legacy one
    assert store.load().generation == 1 and store._read(store.previous, None).version == 1


def test_legacy_checkpoint_without_configuration_says_it_was_not_checked(store):
    store.run_dir.mkdir(parents=True)
    with open(store.newest, "wb") as fh:
        np.savez(fh, step=np.asarray(5), position=np.zeros((2, 3)))
    ck = store.load()
    assert ck.version == 1 and len(ck.warnings) == 1 and "records no configuration" in ck.warnings[0]
    assert not ck.fell_back and ck.path == store.newest  # a note: the newest file was used


def test_damaged_legacy_checkpoint_is_reported(store):
    _legacy(store.newest, CFG)
    data = bytearray(store.newest.read_bytes())
    off = bytes(data).find(np.ones((4, 3)).tobytes())
    data[off + 5] ^= 0xFF  # the zip CRC of that member catches it
    store.newest.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="damaged"):
        store.load()
