"""The command line: validation errors, info, refusing to overwrite, kill -9 then --resume
(signals, the lock and damaged files: test_signals.py, test_resume_damage.py)."""

import os
import signal
import subprocess
import sys
import time

CASE = """
[system]
n_particles = 60
volume_fraction = 0.35
size_ratio = 1.4
seed = 3
[flow]
type = "steady"
shear_rate = 0.05
strain = {strain}
[contact]
friction = 0.5
[integrator]
type = "inertial"
dt = 2e-4
[output]
stress_samples_per_unit_strain = 2000
frames_per_unit_strain = 50
checkpoint_interval = 0.2
"""


def rheodem(*args, **kw):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "rheodem.cli", *args], capture_output=True, text=True, env=env, **kw)


def test_bad_config_fails_before_work(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[flow]\ntype = "oscillatory"\nangular_frequency = 0.1\n')
    r = rheodem("run", str(cfg), "--out", str(tmp_path / "r"))
    assert r.returncode != 0
    assert "[flow] strain_amplitude: required" in r.stderr
    assert not (tmp_path / "r").exists()


def test_run_info_and_no_overwrite(tmp_path):
    cfg = tmp_path / "case.toml"
    cfg.write_text(CASE.format(strain=0.002))
    out = tmp_path / "run"
    r = rheodem("run", str(cfg), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "eta_r" in r.stdout  # the summary at the end
    assert "strain 0.002/0.002 (100.0%)" in r.stderr  # the progress display
    assert not (out / "run.lock").exists()
    info = rheodem("info", str(out))
    assert info.returncode == 0 and "finished" in info.stdout and "100.0%" in info.stdout
    assert "state      finished" in info.stdout
    again = rheodem("run", str(cfg), "--out", str(out), "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr
    assert rheodem("info", str(tmp_path / "nothing")).returncode == 1


def test_kill_then_resume_equals_uninterrupted(tmp_path):
    cfg = tmp_path / "case.toml"
    cfg.write_text(CASE.format(strain=0.4))
    ref = tmp_path / "ref"
    assert rheodem("run", str(cfg), "--out", str(ref), "--quiet").returncode == 0
    out = tmp_path / "killed"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "rheodem.cli", "run", str(cfg), "--out", str(out), "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    ckpt = out / "checkpoint.npz"
    # wait until the run has checkpointed past its start, then kill it hard
    while time.time() < deadline:
        time.sleep(0.1)
        if ckpt.exists() and (out / "stress.csv").exists() and (out / "stress.csv").stat().st_size > 20000:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    rows_before = (out / "stress.csv").read_text().count("\n")
    assert rows_before < (ref / "stress.csv").read_text().count("\n"), "the run finished before the kill"
    r = rheodem("run", str(cfg), "--out", str(out), "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (out / "stress.csv").read_text() == (ref / "stress.csv").read_text()
    assert (out / "stress_tensors.csv").read_text() == (ref / "stress_tensors.csv").read_text()
