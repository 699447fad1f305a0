"""Damaged files on ``rheodem run --resume``, end to end through the command and the real driver.

Every case starts from a copy of one run directory left as a killed run leaves it: a
checkpoint at step K1 while the outputs (rows, frames) go on to step K2 > K1. Then one file is
damaged (truncated, zeroed, random bytes, another configuration) and the run is resumed:

- damage after the checkpoint is dropped and the result is byte-identical to an
  uninterrupted run;
- a damaged newest checkpoint falls back to the previous generation (a warning naming it),
  with the same result;
- damage before the checkpoint, no usable checkpoint, or another configuration is refused
  before any work, with a message naming the file and what to do, and the data before the
  checkpoint left as it was.

Disk full (a real 256 KiB tmpfs) and a read-only file system: the message names the path and
the run resumes to the same result once there is space.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest
from run_helpers import (
    assert_same_frames,
    assert_same_outputs,
    rheodem,
    run_json,
    write_case,
)

from rheodem.cli import main
from rheodem.simulation import Simulation

CYCLES = 4  # 801 adaptive steps, 401 rows, 41 frames
K1, K2 = 300, 520  # checkpoint step, and how far the outputs went on before the "kill"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """(config, uninterrupted run, killed run: checkpoint at K1, outputs to K2, and its row/frame counts)."""
    root = tmp_path_factory.mktemp("damage")
    cfg = write_case(root / "case.toml", cycles=CYCLES)
    ref = root / "ref"
    Simulation(cfg, ref, quiet=True).run()
    killed = root / "killed"
    Simulation(cfg, killed, quiet=True).run(stop_at_step=K1)
    saved = {name: (killed / name).read_bytes() for name in ("checkpoint.npz", "checkpoint.prev.npz", "run.json")}
    at_k1 = {name: (killed / name).stat().st_size for name in ("stress.csv", "stress_tensors.csv", "trajectory.gsd")}
    Simulation(cfg, killed, quiet=True).run(resume=True, stop_at_step=K2)
    for name, data in saved.items():  # back to the checkpoint at K1: as if killed at K2
        (killed / name).write_bytes(data)
    meta = run_json(killed)
    assert meta["checkpoint"]["step"] == K1
    assert (killed / "stress.csv").stat().st_size > at_k1["stress.csv"]
    return cfg, ref, killed, at_k1


@pytest.fixture()
def run(tmp_path, base):
    cfg, ref, killed, at_k1 = base
    d = tmp_path / "run"
    shutil.copytree(killed, d)
    return cfg, ref, d, at_k1


def resume(cfg: Path, d: Path, capsys) -> tuple[int, str]:
    code = main(["run", str(cfg), "--out", str(d), "--resume", "--quiet"])
    cap = capsys.readouterr()
    return code, cap.err


def _zero(path: Path, start: int, length: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(start)
        fh.write(b"\0" * length)


def _random(path: Path, start: int, length: int, seed: int = 1) -> None:
    with open(path, "r+b") as fh:
        fh.seek(start)
        fh.write(np.random.default_rng(seed).integers(0, 256, length, dtype=np.uint8).tobytes())


def _append(path: Path, data: bytes) -> None:
    with open(path, "ab") as fh:
        fh.write(data)


def _snapshot(d: Path, at_k1: dict) -> dict:
    """The data before the checkpoint (the CSV prefixes up to K1; the checkpoint files)."""
    out = {name: (d / name).read_bytes()[:at_k1[name]] for name in ("stress.csv", "stress_tensors.csv")}
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):
        out[name] = (d / name).read_bytes()
    return out


# ---------------------------------------------------------------------- damage after the checkpoint: dropped
AFTER = {
    "zero-filled tail": lambda p, k1: _zero(p, k1 + 50, p.stat().st_size - k1 - 50),
    "zeros appended": lambda p, k1: _append(p, b"\0" * 4096),
    "random tail": lambda p, k1: _random(p, k1 + 10, p.stat().st_size - k1 - 10),
    "random bytes appended": lambda p, k1: _append(p, np.random.default_rng(2).bytes(3000)),
    "cut mid-line": lambda p, k1: os.truncate(p, p.stat().st_size - 37),
    "cut at the checkpoint": lambda p, k1: os.truncate(p, k1),
}


@pytest.mark.parametrize("name", ["stress.csv", "stress_tensors.csv"])
@pytest.mark.parametrize("how", list(AFTER))
def test_csv_damage_after_the_checkpoint_is_dropped_and_the_result_is_exact(run, capsys, name, how):
    cfg, ref, d, at_k1 = run
    AFTER[how](d / name, at_k1[name])
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert_same_outputs(ref, d, frames=False)
    notes = run_json(d)["resumes"][-1]["notes"]
    assert any(name in n and "dropped" in n for n in notes) == (how != "cut at the checkpoint"), notes


@pytest.mark.parametrize("how", ["random bytes appended", "zeros appended", "zero-filled last 200 bytes"])
def test_trajectory_damage_after_the_checkpoint_is_dropped(run, capsys, how):
    """What a kill or a full disk during an append leaves: unindexed bytes after the last frame, or a
    last frame whose data cannot be read (GSD's index stays intact; a file cut short does not open)."""
    cfg, ref, d, _ = run
    p = d / "trajectory.gsd"
    if how == "random bytes appended":
        _append(p, np.random.default_rng(3).bytes(5000))
    elif how == "zeros appended":
        _append(p, b"\0" * 5000)
    else:
        _zero(p, p.stat().st_size - 200, 200)
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert_same_outputs(ref, d)


@pytest.mark.parametrize("how", ["truncated", "zeroed", "random bytes", "not a zip"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_generation(run, capsys, how):
    cfg, ref, d, _ = run
    p = d / "checkpoint.npz"
    size = p.stat().st_size
    if how == "truncated":
        os.truncate(p, size // 2)
    elif how == "zeroed":
        _zero(p, 0, size)
    elif how == "random bytes":
        _random(p, size // 3, 2000)
    else:
        p.write_bytes(b"this is not a checkpoint\n")
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert "warning: checkpoint.npz damaged" in err and "resuming from checkpoint.prev.npz" in err
    assert_same_outputs(ref, d)


def test_a_missing_or_garbled_run_json_is_rebuilt_from_the_checkpoint(run, capsys):
    cfg, ref, d, _ = run
    started = run_json(d)["started"]
    (d / "run.json").write_bytes(b"\0" * 300)
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert "run.json cannot be read" in err
    assert_same_outputs(ref, d)
    meta = run_json(d)
    assert meta["status"] == "finished" and meta["started"] == started


# ---------------------------------------------------------------------- refused before any work
def _refused(cfg, d, capsys, at_k1, damaged, *words):
    """Resume is refused naming the file; the damaged file is untouched, and so is the data before
    the checkpoint in the others (files repaired before the damaged one only lose rows after it)."""
    before = _snapshot(d, at_k1)
    damaged_before = (d / damaged).read_bytes()
    code, err = resume(cfg, d, capsys)
    assert code == 1, err
    assert err.startswith("rheodem run: --resume: "), err
    for w in [str(d / damaged), *words]:
        assert w in err, (w, err)
    assert "Traceback" not in err
    assert _snapshot(d, at_k1) == before
    assert (d / damaged).read_bytes() == damaged_before
    assert not (d / "run.lock").exists()
    meta = run_json(d)
    assert meta["status"] == "failed" and meta["resumable"] is False and damaged in meta["error"]
    return err


@pytest.mark.parametrize("how", ["zeroed rows", "random bytes", "a row cut short"])
def test_stress_csv_damaged_before_the_checkpoint_is_refused(run, capsys, how):
    cfg, _, d, at_k1 = run
    p = d / "stress.csv"
    if how == "zeroed rows":
        _zero(p, 3000, 700)
    elif how == "random bytes":
        _random(p, 5000, 300)
    else:  # a line of the middle loses its end (and the newline)
        data = p.read_bytes()
        i = data.index(b"\n", 4000)
        p.write_bytes(data[:i - 30] + data[i + 1:])
    _refused(cfg, d, capsys, at_k1, "stress.csv", "stress.csv line ", "remove the run directory")


def test_stress_tensors_csv_cut_before_the_checkpoint_is_refused(run, capsys):
    cfg, _, d, at_k1 = run
    p = d / "stress_tensors.csv"
    os.truncate(p, at_k1["stress_tensors.csv"] // 2)
    _refused(cfg, d, capsys, {**at_k1, "stress_tensors.csv": at_k1["stress_tensors.csv"] // 2}, "stress_tensors.csv",
             "rows before the checkpoint are missing")


@pytest.mark.parametrize("how", ["truncated to half", "zeroed", "random bytes over the start"])
def test_a_trajectory_damaged_before_the_checkpoint_is_refused_and_can_be_moved_aside(run, capsys, how):
    cfg, ref, d, at_k1 = run
    p = d / "trajectory.gsd"
    size = p.stat().st_size
    if how == "truncated to half":
        os.truncate(p, at_k1["trajectory.gsd"] // 2)
    elif how == "zeroed":
        _zero(p, 0, size)
    else:
        _random(p, 0, 4096)
    _refused(cfg, d, capsys, at_k1, "trajectory.gsd", "mv trajectory.gsd trajectory.damaged.gsd")
    # what the message says to do: move it aside and resume again -> a fresh trajectory from the checkpoint
    p.rename(d / "trajectory.damaged.gsd")
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert "trajectory.gsd is missing: a fresh trajectory starts at the checkpoint" in err
    assert_same_outputs(ref, d, frames=False)
    import gsd.hoomd

    with gsd.hoomd.open(ref / "trajectory.gsd") as f:
        after = sum(1 for fr in f if fr.configuration.step > K1)
        total = len(f)
    assert_same_frames(ref / "trajectory.gsd", p, start_b=total - after)  # the frames after the checkpoint
    with gsd.hoomd.open(p) as f:
        header = json.loads(bytes(f[0].log["rheodem/run_json"]))  # the run's metadata travels with it again
    assert header["config"]["flow"]["cycles"] == CYCLES


@pytest.mark.parametrize("how", ["both zeroed", "both truncated", "newest random, previous missing"])
def test_no_usable_checkpoint_is_refused_naming_each_file(run, capsys, how):
    cfg, _, d, _ = run
    new, prev = d / "checkpoint.npz", d / "checkpoint.prev.npz"
    if how == "both zeroed":
        for p in (new, prev):
            _zero(p, 0, p.stat().st_size)
    elif how == "both truncated":
        for p in (new, prev):
            os.truncate(p, 1000)
    else:
        _random(new, 100, 5000)
        prev.unlink()
    before = {n: (d / n).read_bytes() for n in ("stress.csv", "stress_tensors.csv", "trajectory.gsd")}
    code, err = resume(cfg, d, capsys)
    assert code == 1 and "Traceback" not in err, err
    assert f"no usable checkpoint in {d}" in err and str(new) in err and str(prev) in err
    assert "remove the run directory" in err
    assert {n: (d / n).read_bytes() for n in before} == before  # nothing touched: refused before the repair
    assert run_json(d)["status"] == "failed"


def test_checkpoints_of_another_configuration_are_refused(run, capsys, tmp_path):
    cfg, _, d, _ = run
    other_cfg = write_case(tmp_path / "other.toml", cycles=CYCLES, seed=11)
    other = tmp_path / "other"
    Simulation(other_cfg, other, quiet=True).run(stop_at_step=50)
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):
        shutil.copy(other / name, d / name)
    meta_before = (d / "run.json").read_bytes()
    code, err = resume(cfg, d, capsys)
    assert code == 1, err
    assert "hold a run of a different configuration (checkpoint.npz, checkpoint.prev.npz)" in err
    assert "resume with the configuration the run was started with" in err
    assert (d / "run.json").read_bytes() == meta_before  # not touched


def test_resuming_with_another_configuration_file_is_refused(run, capsys, tmp_path):
    cfg, _, d, _ = run
    other_cfg = write_case(tmp_path / "other.toml", cycles=CYCLES + 1)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    code, err = resume(other_cfg, d, capsys)
    assert code == 1, err
    assert f"{d / 'run.json'} holds a run of a different configuration (started from {cfg.resolve()})" in err
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before  # nothing touched
    # and a fresh run into it is refused too: it holds a run
    code = main(["run", str(other_cfg), "--out", str(d), "--quiet"])
    assert code == 2 and "already holds a run" in capsys.readouterr().err


def test_resume_without_a_checkpoint_says_to_start_the_run(tmp_path, capsys, base):
    cfg = base[0]
    d = tmp_path / "empty"
    d.mkdir()
    code, err = resume(cfg, d, capsys)
    assert code == 1 and "nothing to resume from: run without --resume to start the run" in err


# ---------------------------------------------------------------------- full disk and read-only
@pytest.fixture()
def tmpfs(tmp_path):
    """A real tmpfs of 256 KiB (root only; otherwise skipped); yields (mount point, remount(options))."""
    if os.name != "posix" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tmpfs")
    mnt = tmp_path / f"tmpfs-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")

    def remount(options: str) -> None:
        subprocess.run(["mount", "-o", f"remount,{options}", str(mnt)], check=True, capture_output=True)

    try:
        yield mnt, remount
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_fails_naming_the_path_and_the_run_resumes_exactly(tmpfs, base):
    cfg, ref, _, _ = base
    mnt, remount = tmpfs
    out = mnt / "run"
    r = rheodem("run", str(cfg), "--out", str(out), "--quiet")  # ~600 kB of output into 256 KiB
    assert r.returncode == 74, (r.returncode, r.stderr)
    assert f"rheodem run: cannot write {out}/" in r.stderr and "no space left on the device" in r.stderr
    assert "--resume" in r.stderr and "Traceback" not in r.stderr
    assert not (out / "run.lock").exists()
    meta = run_json(out)  # "failed", resumable -- or still "running" when even run.json could not be written
    assert meta["status"] in ("failed", "running")
    if meta["status"] == "failed":
        assert meta["resumable"] is True and "no space left" in meta["error"]
    remount("size=4m")
    r = rheodem("run", str(cfg), "--out", str(out), "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert_same_outputs(ref, out)
    assert run_json(out)["status"] == "finished"


def test_a_read_only_file_system_is_reported_before_any_work(tmpfs, base, capsys):
    cfg, _, killed, _ = base
    mnt, remount = tmpfs
    remount("size=4m")
    d = mnt / "run"
    shutil.copytree(killed, d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    remount("ro")
    for extra in (["--resume"], []):
        code = main(["run", str(cfg), "--out", str(d), "--quiet", *extra])
        err = capsys.readouterr().err
        assert code == 74, err
        assert f"rheodem run: cannot write {d}" in err and "the file system is read-only" in err, err
        assert "--resume" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
    code = main(["run", str(cfg), "--out", str(mnt / "new"), "--quiet"])
    assert code == 74 and f"cannot write {mnt / 'new'}" in capsys.readouterr().err


def _without_threads(cfg: dict) -> dict:
    out = json.loads(json.dumps(cfg))
    del out["integrator"]["threads"]
    return out


def test_a_run_started_before_a_key_existed_resumes_when_the_key_is_at_its_default(run, capsys):
    """A run recorded by a version without ``[integrator] threads`` (run.json and both
    checkpoints lack the key) resumes under this one, to the uninterrupted result."""
    from rheodem.storage.checkpoint import CheckpointStore

    cfg, ref, d, _ = run
    meta = run_json(d)
    older = _without_threads(meta["config"])
    meta["config"] = older
    (d / "run.json").write_text(json.dumps(meta, indent=2))
    ck = CheckpointStore(d).load()
    store = CheckpointStore(d, config_json=json.dumps(older))
    for _ in range(2):  # both generations hold the older configuration
        store.save(ck.arrays, ck.meta)
    assert "threads" not in json.loads(CheckpointStore(d).load().config_json)["integrator"]
    code, err = resume(cfg, d, capsys)
    assert code == 0, err
    assert_same_outputs(ref, d)
    assert "threads" in run_json(d)["config"]["integrator"]  # recorded as run from here on


def test_as_recorded_accepts_only_added_keys_at_their_defaults():
    from rheodem.config import as_recorded, resolve_config

    cur = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01, "strain": 1.0}})
    old = _without_threads(cur)
    assert as_recorded(cur, old) == old
    assert as_recorded(cur, cur) == cur
    set_one = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01, "strain": 1.0},
                              "integrator": {"threads": 1}})
    assert as_recorded(set_one, old) is None  # the new key set to a value of its own: another run
    extra = json.loads(json.dumps(old))
    extra["integrator"]["removed_key"] = 1
    shaped = as_recorded(cur, extra)
    assert shaped is not None and shaped != extra  # a key removed since: the comparison fails
    other = json.loads(json.dumps(old))
    other["flow"]["shear_rate"] = 0.02
    assert as_recorded(cur, other) != other


def test_as_recorded_accepts_a_section_added_at_its_defaults():
    from rheodem.config import as_recorded, resolve_config

    cur = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01, "strain": 1.0}})
    old = json.loads(json.dumps(cur))
    del old["neighbors"]  # as if [neighbors] had come later, every key at its default
    assert as_recorded(cur, old) == old
    changed = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01, "strain": 1.0},
                              "neighbors": {"skin": 0.5}})
    assert as_recorded(changed, old) is None
