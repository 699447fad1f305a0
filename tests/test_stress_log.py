"""The stress log: the text of its rows, and that every row a checkpoint counts is on disk
before the checkpoint (fsynced once per checkpoint, not once per chunk)."""

from __future__ import annotations

import os

import numpy as np

from rheodem.integrators.samples import N_SAMPLE_COLS
from rheodem.observers.stress_log import StressLog, format_rows
from rheodem.simulation import Simulation
from rheodem.storage import checkpoint as checkpoint_module


def test_rows_are_written_as_the_per_value_format_wrote_them():
    rng = np.random.default_rng(4)
    table = rng.standard_normal((40, 9)) * 10.0 ** rng.integers(-300, 300, (40, 9))
    table[:, 0] = np.arange(40) * 123456789.0  # the step column
    table[1, 2], table[2, 3], table[3, 4], table[4, 5] = np.nan, -0.0, np.inf, 1.0 / 3.0
    old = "".join(f"{int(r[0])}," + ",".join(f"{v:.16g}" for v in r[1:]) + "\n" for r in table)
    assert format_rows(table) == old
    assert format_rows(table[:0]) == ""
    # and the text reads back to the same doubles where %.16g is exact (integers, binary fractions)
    exact = np.arange(12.0).reshape(3, 4) / 8.0
    back = np.loadtxt(format_rows(exact).splitlines(), delimiter=",")
    np.testing.assert_array_equal(back[:, 1:], exact[:, 1:])


def test_append_does_not_fsync_and_sync_does_once(tmp_path, monkeypatch):
    synced = []
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(os.readlink(f"/proc/self/fd/{fd}")))
    log = StressLog(tmp_path)
    log.open()
    synced.clear()  # the headers' atomic writes
    rows = np.zeros((3, N_SAMPLE_COLS))
    rows[:, 0] = [1, 2, 3]
    log.append(rows)
    log.append(rows)
    assert synced == []
    log.sync()
    assert sorted(os.path.basename(p) for p in synced) == ["stress.csv", "stress_tensors.csv"]
    n = len(synced)
    log.sync()  # nothing new: no fsync
    assert len(synced) == n
    assert (tmp_path / "stress.csv").read_text().count("\n") == 1 + 6


def test_every_row_a_checkpoint_counts_is_fsynced_before_it(tmp_path, monkeypatch):
    """The checkpoint records the stress rows; resume trusts that many rows to be on disk."""
    events: list[tuple[str, object]] = []
    real_fsync = os.fsync

    def fsync(fd):
        path = os.readlink(f"/proc/self/fd/{fd}")
        if path.endswith("stress.csv"):
            events.append(("fsync", sum(1 for _ in open(path)) - 1))
        real_fsync(fd)

    real_save = checkpoint_module.CheckpointStore.save

    def save(self, arrays, meta):
        events.append(("checkpoint", meta["rows"]))
        return real_save(self, arrays, meta)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(checkpoint_module.CheckpointStore, "save", save)
    cfg = {"system": {"n_particles": 30, "volume_fraction": 0.3, "seed": 2},
           "flow": {"type": "steady", "shear_rate": 0.01, "strain": 0.02},
           "integrator": {"type": "inertial", "dt": 2e-4},
           "output": {"stress_samples_per_unit_strain": 2000, "checkpoint_interval": 1e-6}}
    Simulation(cfg, tmp_path / "run", quiet=True).run()
    checkpoints = [i for i, e in enumerate(events) if e[0] == "checkpoint"]
    assert len(checkpoints) >= 3
    for i in checkpoints:
        rows = events[i][1]
        synced = [e[1] for e in events[:i] if e[0] == "fsync"]
        assert rows == 0 or (synced and max(synced) >= rows), (i, rows, synced)
    # fewer fsyncs of the log than chunks that wrote rows would have cost: one per checkpoint at most
    assert sum(e[0] == "fsync" for e in events) <= len(checkpoints)
