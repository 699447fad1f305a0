"""``rheodem sweep --slurm`` without SLURM: the settings are checked before anything is
submitted (the key named), the job script is what the docs say, the TLS scheduler the sweep
code starts refuses a client without its certificate, and a plain tcp:// --scheduler warns."""

from __future__ import annotations

import socket
import ssl
import warnings
from pathlib import Path

import pytest
from sweep_helpers import write_sweep

pytest.importorskip("distributed")

from rheodem.cli import main  # noqa: E402
from rheodem.sweep import cluster as cluster_mod  # noqa: E402
from rheodem.sweep.cluster import (UnencryptedSchedulerWarning, check_scheduler_address, format_walltime,  # noqa: E402
                                   parse_walltime, slurm_settings)
from rheodem.sweep.spec import SweepError, load_sweep  # noqa: E402


@pytest.mark.parametrize("text, seconds", [("30", 1800), ("05:30", 330), ("04:00:00", 14400), ("1-00", 86400),
                                           ("2-03:04", 2 * 86400 + 3 * 3600 + 240),
                                           ("1-02:03:04", 86400 + 7384), (90, 5400)])
def test_walltime_formats(text, seconds):
    assert parse_walltime(text) == seconds
    assert parse_walltime(format_walltime(seconds)) == seconds


@pytest.mark.parametrize("table, key", [
    ({}, "cluster.walltime"),
    ({"walltime": "tomorrow"}, "cluster.walltime"),
    ({"walltime": "00:00:00"}, "cluster.walltime"),
    ({"walltime": "1:2:3:4"}, "cluster.walltime"),
    ({"walltime": "01:00:00", "cores": 0}, "cluster.cores"),
    ({"walltime": "01:00:00", "cores": -2}, "cluster.cores"),
    ({"walltime": "01:00:00", "cores": 1.5}, "cluster.cores"),
    ({"walltime": "01:00:00", "memory": "lots"}, "cluster.memory"),
    ({"walltime": "01:00:00", "memory": "0GB"}, "cluster.memory"),
    ({"walltime": "01:00:00", "workers": 0}, "cluster.workers"),
    ({"walltime": "00:02:00", "signal_seconds": 120}, "cluster.signal_seconds"),
    ({"walltime": "01:00:00", "death_timeout": 0}, "cluster.death_timeout"),
    ({"walltime": "01:00:00", "tls_cert": "/x.pem"}, "cluster.tls_ca_file"),
    ({"walltime": "01:00:00", "type": "pbs"}, "cluster.type"),
    ({"walltime": "01:00:00", "queue": "x"}, "queue"),
])
def test_bad_cluster_settings_name_the_key(table, key):
    with pytest.raises(SweepError) as err:
        slurm_settings(table)
    assert key in str(err.value)


def test_settings_and_the_job_script(tmp_path):
    s = slurm_settings({"walltime": "02:00:00", "cores": 4, "memory": "8GB", "workers": 10, "partition": "short",
                        "account": "proj1", "prologue": ["source /opt/venv/bin/activate"],
                        "scheduler_host": "127.0.0.1"})
    assert (s.jobs, s.cores, s.memory_bytes, s.walltime, s.signal_seconds) == (3, 4, 8_000_000_000, "02:00:00", 120)
    pytest.importorskip("dask_jobqueue")
    cluster = cluster_mod.start_slurm_cluster(s, tmp_path / "sweep")
    try:
        script = cluster.job_script()
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        for line in ("#SBATCH -p short", "#SBATCH -A proj1", "#SBATCH -t 02:00:00", "#SBATCH --signal=B:TERM@120",
                     "#SBATCH --cpus-per-task=4", "source /opt/venv/bin/activate", "export NUMBA_NUM_THREADS=1"):
            assert line in script, line
        worker = script.strip().splitlines()[-1]
        assert worker.startswith("exec ") and "--nthreads 1" in worker and "--nworkers 4" in worker
        assert "--tls-ca-file" in worker and "--tls-key" in worker and "--death-timeout 120" in worker
        # a case may outlive many worker jobs (time limits, pre-emption, scancel) before dask gives up on it
        assert cluster.scheduler.allowed_failures == cluster_mod.ALLOWED_FAILURES > 3
        # the temporary key for the jobs is readable by its owner only
        shared = tmp_path / "sweep" / ".cluster"
        assert shared.stat().st_mode & 0o077 == 0 and any(shared.iterdir())
        # the dashboard listens on the loopback only
        dash = cluster.scheduler_info["services"].get("dashboard")
        if dash is not None:
            with pytest.raises(OSError):
                socket.create_connection((_external_ip(), dash), timeout=2).close()
    finally:
        cluster.close()


def _external_ip() -> str:
    """An address of this machine that is not the loopback (a dummy UDP connect picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: nothing is sent
            ip = s.getsockname()[0]
        except OSError:
            ip = "127.0.0.1"
    if ip.startswith("127."):
        pytest.skip("no non-loopback address to test from")
    return ip


def test_a_client_without_the_certificate_is_refused(tmp_path):
    pytest.importorskip("dask_jobqueue")
    pytest.importorskip("cryptography")
    from distributed import Client
    from distributed.security import Security

    s = slurm_settings({"walltime": "00:10:00", "scheduler_host": "127.0.0.1"})
    cluster = cluster_mod.start_slurm_cluster(s, tmp_path / "sweep")
    try:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        host, port = address.removeprefix("tls://").rsplit(":", 1)
        # the sweep's own client, with the certificate: admitted
        with Client(cluster, security=cluster.security, timeout="20s") as client:
            assert client.scheduler_info()["address"] == address
        # plain TCP to the TLS port: the scheduler drops it
        with pytest.raises(Exception):
            Client(address.replace("tls://", "tcp://"), timeout="5s")
        # TLS with a certificate of another CA: refused in the handshake
        with pytest.raises(Exception) as err:
            Client(address, security=Security.temporary(), timeout="5s")
        assert "certificate" in str(err.value).lower() or "TLS" in str(err.value)
        # TLS that trusts the sweep's CA but shows no client certificate: refused by the scheduler
        ca = cluster.security.tls_ca_file
        ctx = ssl.create_default_context(cadata=ca if "\n" in ca else Path(ca).read_text())
        ctx.check_hostname = False
        with socket.create_connection((host, int(port)), timeout=5) as raw:
            with pytest.raises((ssl.SSLError, ConnectionError, OSError)):
                with ctx.wrap_socket(raw) as tls:
                    tls.sendall(b"\0" * 8)
                    if not tls.recv(1):  # TLS 1.3: the refusal arrives with the first read
                        raise ConnectionError("closed by the scheduler")
        # and it listens on the loopback only
        with pytest.raises(OSError):
            socket.create_connection((_external_ip(), int(port)), timeout=2).close()
    finally:
        cluster.close()


def test_bad_slurm_sweep_fails_before_submitting(tmp_path, monkeypatch, capsys):
    def no_cluster(*a, **k):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(cluster_mod, "start_slurm_cluster", no_cluster)
    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2]')
    sweep_dir = load_sweep(path).default_dir()
    assert main(["sweep", str(path), "--slurm", "--quiet"]) == 2
    assert "cluster.walltime" in capsys.readouterr().err
    for args, key in ((["--walltime", "soon"], "cluster.walltime"), (["--walltime", "1:00:00", "--cores", "0"],
                      "cluster.cores"), (["--walltime", "1:00:00", "--memory", "12 parsecs"], "cluster.memory"),
                      (["--walltime", "1:00:00", "--workers", "0"], "--workers")):
        assert main(["sweep", str(path), "--slurm", "--quiet", *args]) == 2
        assert key in capsys.readouterr().err, key
    assert not sweep_dir.exists()  # nothing was done

    # a [cluster] table makes the sweep a SLURM one; its bad key is named the same way
    text = path.read_text() + '\n[cluster]\nwalltime = "01:00:00"\nmemory = "-3GB"\n'
    path.write_text(text)
    assert main(["sweep", str(path), "--quiet"]) == 2
    assert "cluster.memory" in capsys.readouterr().err
    path.write_text(text.replace('"-3GB"', '"4GB"\ncores = 2\nworkers = 5'))
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert "on SLURM: 3 job(s) of 2 worker(s)" in capsys.readouterr().out
    assert main(["sweep", str(path), "--quiet", "--local", "--cores", "2"]) == 2  # SLURM options need SLURM
    assert "--cores" in capsys.readouterr().err
    assert not (sweep_dir / "cases").exists() or not any((sweep_dir / "cases").iterdir())


def test_unencrypted_scheduler_address_warns():
    with pytest.warns(UnencryptedSchedulerWarning, match="unencrypted.*run code as you"):
        check_scheduler_address("tcp://10.0.0.5:8786")
    with pytest.warns(UnencryptedSchedulerWarning):
        check_scheduler_address("login1:8786")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_scheduler_address("tls://10.0.0.5:8786")
        check_scheduler_address("tcp://127.0.0.1:8786")  # this machine only


class _FakeJob:
    def __init__(self, job_id: str):
        self.job_id = job_id


class _FakeCluster:
    """What replace_ended_jobs uses of a SLURMCluster: workers (jobs), worker_spec, scale."""

    def __init__(self, ids):
        self.workers = {f"w{i}": _FakeJob(i) for i in ids}
        self.worker_spec = {name: {} for name in self.workers}
        self.scaled: list[int] = []

    def scale(self, jobs: int) -> None:
        self.scaled.append(jobs)
        k = 0
        while len(self.worker_spec) < jobs:
            self.worker_spec[f"new{k}"] = {}
            k += 1


def test_ended_jobs_are_replaced_and_the_cluster_never_shrinks(monkeypatch):
    monkeypatch.setattr(cluster_mod, "_queued_job_ids", lambda: {"1", "3"})
    c = _FakeCluster(["1", "2", "3"])
    assert cluster_mod.replace_ended_jobs(c, 3) == 1  # job 2 ended: replaced
    assert c.scaled == [3] and "w2" not in c.worker_spec and len(c.worker_spec) == 3
    c = _FakeCluster(["1", "2", "3"])
    assert cluster_mod.replace_ended_jobs(c, 1) == 1  # one case left: not replaced, nothing retired
    assert c.scaled == [] and set(c.worker_spec) == {"w1", "w3"}
    # a job dask-jobqueue dropped after its worker left (planned still, no longer started): replaced too
    c = _FakeCluster(["1", "3"])
    cluster_mod.replace_ended_jobs(c, 2)
    del c.workers["w3"]
    assert cluster_mod.replace_ended_jobs(c, 2) == 1 and "w3" not in c.worker_spec and len(c.worker_spec) == 2
    monkeypatch.setattr(cluster_mod, "_queued_job_ids", lambda: None)  # squeue failed: nothing touched
    c = _FakeCluster(["1", "2"])
    assert cluster_mod.replace_ended_jobs(c, 5) == 0 and c.scaled == [] and len(c.worker_spec) == 2


def test_tls_options_need_a_tls_scheduler(tmp_path, capsys):
    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2]')
    pem = tmp_path / "x.pem"
    pem.write_text("not a certificate")
    assert main(["sweep", str(path), "--tls-cert", str(pem), "--quiet"]) == 2
    assert "tls://" in capsys.readouterr().err
    assert main(["sweep", str(path), "--scheduler", "tls://10.0.0.5:8786", "--tls-cert", str(pem), "--quiet"]) == 2
    assert "--tls-ca-file" in capsys.readouterr().err
    assert main(["sweep", str(path), "--slurm", "--scheduler", "tls://10.0.0.5:8786", "--walltime", "10",
                 "--quiet"]) == 2
    assert "--slurm" in capsys.readouterr().err
