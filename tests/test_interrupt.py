"""Cooperative stop on signals: first one sets the flag, second one ends the process at once."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from rheodem.storage.interrupt import STOP_SIGNALS, StopSignals, exit_code, signal_number

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")

# A stand-in for the driver: chunks of work that Python cannot interrupt (one long C call
# each, like a compiled chunk), the flag polled between them, a "checkpoint", then exit.
DRIVER = textwrap.dedent("""
    import sys, time
    from rheodem.storage.interrupt import StopSignals, exit_code

    def chunk(seconds):                     # no bytecode boundary for `seconds`
        t0 = time.perf_counter()
        n = 2_000_000
        while time.perf_counter() - t0 < seconds:
            sum(range(n))

    with StopSignals() as stop:
        print("ready", flush=True)
        while not stop.requested:
            chunk(0.2)
        print("requested", stop.requested, flush=True)
        chunk(float(sys.argv[1]))           # the checkpoint takes this long
        print("checkpoint written", flush=True)
    sys.exit(exit_code(stop.signal))
""")


def _spawn(checkpoint_seconds: float) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", DRIVER, str(checkpoint_seconds)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    return p


def test_exit_codes():
    assert exit_code("SIGTERM") == 143 and exit_code("SIGINT") == 130 and exit_code("SIGHUP") == 129
    assert exit_code("TERM") == 143 and exit_code(15) == 143 and exit_code(signal.SIGINT) == 130
    assert signal_number("sigterm") == signal.SIGTERM
    with pytest.raises(ValueError, match="not a signal"):
        exit_code("SIGNOPE")
    assert STOP_SIGNALS == ("SIGTERM", "SIGINT", "SIGHUP")


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_first_signal_only_sets_the_flag_then_handlers_are_restored(sig):
    num = getattr(signal, sig)
    before = signal.getsignal(num)
    seen = []
    with StopSignals(on_signal=seen.append) as stop:
        assert stop.installed and stop.requested is None and stop() is None
        os.kill(os.getpid(), num)
        for _ in range(100):  # the handler runs at the next bytecode boundary
            if stop.requested:
                break
            time.sleep(0.01)
        assert stop.requested == sig and stop.signal == sig and stop() == sig and seen == [sig]
        assert stop.exit_code == 128 + num and stop.wait(0)
        assert signal.getsignal(num) == signal.SIG_DFL  # a second one would end the process at once
    assert signal.getsignal(num) == before and not stop.installed


def test_ignored_signals_stay_ignored():
    """``nohup`` ignores SIGHUP: a hang-up must not stop the run."""
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with StopSignals() as stop:
            assert stop.ignored == ("SIGHUP",) and signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.05)
            assert stop.requested is None
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before)


def test_sigterm_finishes_the_chunk_checkpoints_and_exits_143():
    p = _spawn(0.3)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.stdout.readline().strip() == "requested SIGTERM"
    assert p.stdout.readline().strip() == "checkpoint written"
    assert p.wait(timeout=20) == 143
    assert time.monotonic() - t0 < 5


def test_sigint_does_not_raise_keyboard_interrupt_and_exits_130():
    p = _spawn(0.1)
    p.send_signal(signal.SIGINT)
    assert p.stdout.readline().strip() == "requested SIGINT"
    assert p.stdout.readline().strip() == "checkpoint written"
    assert p.wait(timeout=20) == 130


def test_a_second_signal_ends_the_process_at_once_even_inside_a_chunk():
    p = _spawn(30.0)  # a checkpoint that would take 30 s
    p.send_signal(signal.SIGTERM)
    assert p.stdout.readline().strip() == "requested SIGTERM"
    time.sleep(0.3)  # now deep inside an uninterruptible C call
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=5) == -signal.SIGTERM  # the shell shows 143
    assert time.monotonic() - t0 < 2
    assert p.stdout.read() == ""  # no checkpoint message: it did not finish


def test_request_from_code_and_outside_the_main_thread():
    box = {}

    def worker():
        stop = StopSignals()
        box["installed"] = stop.install()
        stop.request("worker shutting down")
        stop.request("second reason")  # the first one is kept
        box["reason"] = stop()
        box["signal"] = stop.signal
        try:
            StopSignals(install=True).install()
        except RuntimeError as exc:
            box["error"] = str(exc)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert box["installed"] is False and box["reason"] == "worker shutting down" and box["signal"] is None
    assert "main thread" in box["error"]
    flag = StopSignals(install=False)
    with flag:
        assert not flag.installed
    threading.Timer(0.05, flag.request, args=("timer",)).start()
    assert flag.wait(5) and flag.requested == "timer" and flag.exit_code is None
    flag.clear()
    assert flag.requested is None and not flag.wait(0)
