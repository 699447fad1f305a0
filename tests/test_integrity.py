"""Repair of appended outputs on resume: damage after the checkpoint dropped, before it refused."""

from __future__ import annotations

import json
import os

import gsd.hoomd
import numpy as np
import pytest

from rheodem.storage.integrity import OutputDamageError, repair_csv, repair_outputs, repair_trajectory

COLS = ("step", "t", "strain", "sxy", "n_pairs")
DT = 0.1


def _row(step: int) -> str:
    t = step * DT
    return f"{step}," + ",".join(f"{v:.16g}" for v in (t, 0.01 * t, np.sin(t), 3.0)) + "\n"


def _csv(path, n_rows: int, cols=COLS) -> bytes:
    text = ",".join(cols) + "\n" + "".join(_row(10 * k) for k in range(n_rows))
    path.write_text(text)
    return text.encode()


def _prefix(n_rows: int) -> bytes:
    return (",".join(COLS) + "\n" + "".join(_row(10 * k) for k in range(n_rows))).encode()


# row k has step 10 k and t = k; a checkpoint at step 60 (t = 6) keeps rows 0..6
T_CKPT, STEP_CKPT, KEEP = 6.0, 60, 7


@pytest.fixture()
def csv(tmp_path):
    p = tmp_path / "stress.csv"
    _csv(p, 12)
    return p


def test_clean_file_is_cut_at_the_checkpoint(csv):
    rep = repair_csv(csv, T_CKPT, step_ckpt=STEP_CKPT, columns=COLS, expected_rows=KEEP)
    assert csv.read_bytes() == _prefix(KEEP)
    assert rep.kept == KEEP and rep.dropped == 5 and rep.changed and rep.last_t == pytest.approx(6.0)
    assert rep.last_step == 60
    again = repair_csv(csv, T_CKPT, step_ckpt=STEP_CKPT, columns=COLS, expected_rows=KEEP)
    assert not again.changed and again.dropped == 0 and csv.read_bytes() == _prefix(KEEP)  # idempotent


def test_a_checkpoint_past_the_last_row_changes_nothing(csv):
    before = csv.read_bytes()
    st = os.stat(csv)
    rep = repair_csv(csv, 100.0, step_ckpt=1000)
    assert not rep.changed and rep.kept == 12 and csv.read_bytes() == before
    assert os.stat(csv).st_mtime_ns == st.st_mtime_ns


def _cut_mid_row(b: bytes) -> bytes:
    return b[:-7]


def _zeros_tail(b: bytes) -> bytes:
    return b + b"\0" * 4096  # a crash after an un-synced append: zero-filled blocks


def _zeros_over_tail(b: bytes) -> bytes:
    k = len(_prefix(9))
    return b[:k] + b"\0" * (len(b) - k)


def _random_tail(b: bytes) -> bytes:
    k = len(_prefix(10))
    return b[:k] + np.random.default_rng(3).bytes(300)


def _garbage_row_after(b: bytes) -> bytes:
    k = len(_prefix(9))
    return b[:k] + b"1e5,not,a,row\n" + b[k:]


def _short_row_after(b: bytes) -> bytes:
    k = len(_prefix(8))
    return b[:k] + b"80,8.0\n" + b[k:]


AFTER = {"cut mid row": _cut_mid_row, "zero bytes appended": _zeros_tail, "zeros over the tail": _zeros_over_tail,
         "random bytes at the end": _random_tail, "garbage row": _garbage_row_after,
         "short row": _short_row_after}


@pytest.mark.parametrize("how", list(AFTER))
def test_damage_after_the_checkpoint_is_dropped_silently(csv, how):
    csv.write_bytes(AFTER[how](csv.read_bytes()))
    rep = repair_csv(csv, T_CKPT, step_ckpt=STEP_CKPT, columns=COLS, expected_rows=KEEP)
    assert csv.read_bytes() == _prefix(KEEP)
    assert rep.kept == KEEP and rep.dropped >= 1 and rep.changed and rep.notes


def test_a_damaged_tail_is_dropped_even_at_the_checkpoint_row(tmp_path):
    p = tmp_path / "stress.csv"
    p.write_bytes(_prefix(KEEP) + b"70,7.000000")  # killed while writing the first row after it
    rep = repair_csv(p, T_CKPT, columns=COLS)
    assert p.read_bytes() == _prefix(KEEP) and rep.dropped == 1


def _garbage_before(b: bytes) -> bytes:
    k = len(_prefix(3))
    return b[:k] + b"garbage\n" + b[k:]


def _zeros_before(b: bytes) -> bytes:
    k = len(_prefix(3))
    return b[:k] + b"\0" * 40 + b[k + 40:]


def _random_before(b: bytes) -> bytes:
    k = len(_prefix(2)) + 3
    return b[:k] + np.random.default_rng(5).bytes(20) + b[k + 20:]


def _nan_before(b: bytes) -> bytes:
    return b.replace(_row(40).encode(), _row(40).encode().replace(b",3\n", b",nan\n"))


def _backwards_before(b: bytes) -> bytes:
    return b.replace(_row(30).encode(), _row(30).encode().replace(b"30,3,", b"30,-3,"))


BEFORE = {"garbage row": (_garbage_before, 5, "has 1 fields, the header has 5"),
          "zeros": (_zeros_before, 5, ""),
          "random bytes": (_random_before, 4, ""),
          "nan": (_nan_before, 6, "non-finite"),
          "time going backwards": (_backwards_before, 5, "backwards")}


@pytest.mark.parametrize("how", list(BEFORE))
def test_damage_before_the_checkpoint_is_an_error_naming_file_and_line(csv, how):
    damage, line, why = BEFORE[how]
    csv.write_bytes(damage(csv.read_bytes()))
    before = csv.read_bytes()
    with pytest.raises(OutputDamageError) as info:
        repair_csv(csv, T_CKPT, step_ckpt=STEP_CKPT, columns=COLS)
    err = info.value
    assert err.path == csv and err.line == line and why in err.reason
    assert str(csv) in str(err) and f"line {line}" in str(err) and "rerun without --resume" in str(err)
    assert csv.read_bytes() == before  # never touched


@pytest.mark.parametrize("content, why", [
    (b"", "empty"),
    (b"\0" * 500, "header"),
    (b"step,t,str", "header is cut off"),
    ("\u00e9t\u00e9,t\n".encode(), "header is damaged"),
])
def test_damaged_or_empty_header(tmp_path, content, why):
    p = tmp_path / "stress.csv"
    p.write_bytes(content)
    with pytest.raises(OutputDamageError, match=why) as info:
        repair_csv(p, T_CKPT)
    assert info.value.line == 1


def test_missing_file_and_other_header(tmp_path):
    with pytest.raises(OutputDamageError, match="is missing"):
        repair_csv(tmp_path / "stress.csv", T_CKPT)
    p = tmp_path / "stress.csv"
    _csv(p, 12, cols=("step", "t", "strain", "sxy", "other"))
    with pytest.raises(OutputDamageError, match="another version"):
        repair_csv(p, T_CKPT, columns=COLS)
    # nothing was expected before the checkpoint: a missing file is recreated
    rep = repair_csv(tmp_path / "fresh.csv", 0.0, columns=COLS, expected_rows=0)
    assert rep.missing and (tmp_path / "fresh.csv").read_text() == ",".join(COLS) + "\n"


def test_rows_missing_before_the_checkpoint_are_found_with_expected_rows(csv):
    csv.write_bytes(_prefix(5))  # truncated exactly at a line end, before the checkpoint
    with pytest.raises(OutputDamageError, match="5 rows up to the checkpoint.*after 7.*missing"):
        repair_csv(csv, T_CKPT, columns=COLS, expected_rows=KEEP)
    csv.write_bytes(_prefix(5) + b"50,5.0000")  # and cut mid-row
    with pytest.raises(OutputDamageError, match="line 7 is cut off"):
        repair_csv(csv, T_CKPT, columns=COLS, expected_rows=KEEP)


def test_a_file_of_another_run_is_recognised_by_its_steps(tmp_path):
    p = tmp_path / "stress.csv"
    p.write_text(",".join(COLS) + "\n" + "".join(f"{20 * k},{k * DT * 10:.16g},0,0,3\n" for k in range(12)))
    with pytest.raises(OutputDamageError, match="beyond the checkpoint's step 60: not this run's file") as info:
        repair_csv(p, T_CKPT, step_ckpt=STEP_CKPT)
    assert info.value.line == 6  # step 80 at t = 4


def test_large_file_validated_in_batches(tmp_path):
    p = tmp_path / "stress_tensors.csv"
    n = 45_000
    cols = ("step", "t") + tuple(f"c{k}" for k in range(54))
    body = "".join(f"{k}," + f"{k * 0.001:.16g}," + ",".join(["1.5"] * 54) + "\n" for k in range(n))
    bad = 30_123  # a non-finite value deep in the second batch, before the checkpoint
    lines = body.splitlines(keepends=True)
    lines[bad] = lines[bad].replace(",1.5,", ",inf,", 1)
    p.write_text(",".join(cols) + "\n" + "".join(lines))
    with pytest.raises(OutputDamageError, match="non-finite") as info:
        repair_csv(p, 40.0, columns=cols)
    assert info.value.line == bad + 2
    lines[bad] = lines[bad].replace(",inf,", ",1.5,", 1)
    p.write_text(",".join(cols) + "\n" + "".join(lines))
    rep = repair_csv(p, 40.0, columns=cols)
    assert rep.kept == 40_001 and rep.dropped == n - 40_001


def test_repair_outputs_requires_both_files_to_agree(tmp_path):
    _csv(tmp_path / "stress.csv", 12)
    (tmp_path / "stress_tensors.csv").write_bytes(_prefix(4))
    with pytest.raises(OutputDamageError, match="stress_tensors.csv.*4 rows.*stress.csv holds 7"):
        repair_outputs(tmp_path, T_CKPT, STEP_CKPT)


# ---------------------------------------------------------------------- trajectory
def _traj(path, n_frames: int, with_time: bool = True, step_of=lambda i: 20 * i, time_of=lambda i: 2.0 * i):
    """Frames like rheodem's TrajectoryWriter: frame i at step 20 i, t = 2 i (checkpoint at t = 6: 4 frames)."""
    rng = np.random.default_rng(0)
    with gsd.hoomd.open(path, "w") as f:
        for i in range(n_frames):
            fr = gsd.hoomd.Frame()
            fr.configuration.step = step_of(i)
            fr.configuration.box = [10, 10, 10, 0.1 * i, 0, 0]
            fr.particles.N = 30
            fr.particles.types = ["A", "B"]
            fr.particles.typeid = (np.arange(30) % 2).astype(np.uint32)
            fr.particles.position = rng.random((30, 3)).astype(np.float32)
            fr.log["particles/position64"] = rng.random((30, 3))
            if with_time:
                fr.log["rheodem/time"] = np.array([time_of(i)])
            if i == 0:
                fr.log["rheodem/run_json"] = np.frombuffer(json.dumps({"seed": 1}).encode(), np.uint8).copy()
            f.append(fr)
            f.flush()


def _frames(path):
    with gsd.hoomd.open(path, "r") as f:
        return [(int(fr.configuration.step), fr.particles.position.copy(), fr.log["particles/position64"].copy(),
                 list(fr.configuration.box), fr.particles.types, fr.particles.typeid.copy()) for fr in f]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x[0] == y[0] and x[3] == y[3] and x[4] == y[4]
        for u, v in zip(x[1:3] + x[5:], y[1:3] + y[5:], strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.fixture()
def traj(tmp_path):
    p = tmp_path / "trajectory.gsd"
    _traj(p, 8)
    return p


def test_trajectory_frames_after_the_checkpoint_are_dropped(traj):
    ref = _frames(traj)
    rep = repair_trajectory(traj, 6.0, step_ckpt=60, expected_frames=4)
    assert rep.kept == 4 and rep.dropped == 4 and rep.changed and rep.last_t == 6.0 and rep.last_step == 60
    _same(_frames(traj), ref[:4])
    with gsd.hoomd.open(traj, "r") as f:
        assert json.loads(bytes(f[0].log["rheodem/run_json"]))["seed"] == 1
        assert f[3].log["rheodem/time"][0] == 6.0
    with gsd.hoomd.open(traj, "r+") as f:  # the driver appends after the repair
        f.append(gsd.hoomd.Frame())
    assert len(_frames(traj)) == 5
    assert not list(traj.parent.glob("*.tmp*"))


def test_trajectory_already_at_the_checkpoint_is_not_touched(traj):
    st = os.stat(traj)
    rep = repair_trajectory(traj, 100.0, step_ckpt=1000)
    assert not rep.changed and rep.kept == 8 and os.stat(traj).st_mtime_ns == st.st_mtime_ns


def test_legacy_trajectory_without_time_uses_steps(tmp_path):
    p = tmp_path / "trajectory.gsd"
    _traj(p, 6, with_time=False)
    rep = repair_trajectory(p, 6.0, step_ckpt=60)
    assert rep.kept == 4 and [f[0] for f in _frames(p)] == [0, 20, 40, 60]
    _traj(p, 6, with_time=False)
    with pytest.raises(OutputDamageError, match="no rheodem/time log"):
        repair_trajectory(p, 6.0)


def test_a_cut_last_frame_is_dropped(traj):
    """The last frame's data cut (the index intact): frames 0-6 stay readable."""
    ref = _frames(traj)
    os.truncate(traj, traj.stat().st_size - 1)
    rep = repair_trajectory(traj, 6.0, step_ckpt=60, expected_frames=4)
    assert rep.kept == 4 and rep.changed
    _same(_frames(traj), ref[:4])


def test_cut_off_frames_before_the_checkpoint_are_detected(traj):
    os.truncate(traj, traj.stat().st_size - 1)
    with pytest.raises(OutputDamageError, match="7 frames up to the checkpoint.*after 8"):
        repair_trajectory(traj, 100.0, step_ckpt=1000, expected_frames=8)


def _zeros(p):
    p.write_bytes(b"\0" * p.stat().st_size)


def _random_header(p):
    b = bytearray(p.read_bytes())
    b[40:120] = np.random.default_rng(2).bytes(80)
    p.write_bytes(bytes(b))


def _deep_cut(p):
    os.truncate(p, 400)


@pytest.mark.parametrize("damage", [_zeros, _random_header, _deep_cut])
def test_unreadable_trajectory_error_or_moved_aside(traj, damage):
    damage(traj)
    before = traj.read_bytes()
    with pytest.raises(OutputDamageError) as info:
        repair_trajectory(traj, 6.0, step_ckpt=60)
    msg = str(info.value)
    assert str(traj) in msg and "mv trajectory.gsd trajectory.damaged.gsd" in msg and "without --resume" in msg
    assert traj.read_bytes() == before
    rep = repair_trajectory(traj, 6.0, step_ckpt=60, on_damage="restart")
    assert rep.restarted and rep.moved_to == traj.with_name("trajectory.damaged.gsd") and not traj.exists()
    assert rep.moved_to.read_bytes() == before and "fresh trajectory" in rep.notes[-1]
    traj.write_bytes(before)
    assert repair_trajectory(traj, 6.0, step_ckpt=60, on_damage="restart").moved_to.name == "trajectory.damaged-2.gsd"


def test_missing_trajectory_is_a_note_not_an_error(tmp_path):
    rep = repair_trajectory(tmp_path / "trajectory.gsd", 6.0, step_ckpt=60)
    assert rep.missing and not rep.changed and "fresh trajectory" in rep.notes[0]


def test_trajectory_of_another_run_is_refused(tmp_path):
    p = tmp_path / "trajectory.gsd"
    _traj(p, 8, step_of=lambda i: 40 * i)  # another dt: the same times at other steps
    with pytest.raises(OutputDamageError, match="beyond the checkpoint's step 60: not this run's file"):
        repair_trajectory(p, 6.0, step_ckpt=60)


def test_repair_outputs_all_three(tmp_path):
    _csv(tmp_path / "stress.csv", 12)
    _csv(tmp_path / "stress_tensors.csv", 12)
    _traj(tmp_path / "trajectory.gsd", 8)
    reps = repair_outputs(tmp_path, T_CKPT, STEP_CKPT, expected_rows=KEEP, expected_frames=4,
                          summary_columns=COLS, tensor_columns=COLS)
    assert [r.kept for r in reps.values()] == [7, 7, 4]
    assert (tmp_path / "stress.csv").read_bytes() == _prefix(KEEP)
