"""Tiny cases and sweep files for the sweep tests (tens of milliseconds per case)."""

from __future__ import annotations

from pathlib import Path

#: A steady-shear case of 40 spheres, 2000 inertial steps (strain 0.004).
TINY_SS = """\
[system]
n_particles = 40
volume_fraction = 0.30
seed = 1

[flow]
type = "steady"
shear_rate = 0.01
strain = 0.004

[integrator]
type = "inertial"
dt = 2e-4

[output]
stress_samples_per_unit_strain = 25000
frames_per_unit_strain = 1000
checkpoint_interval = 1e9
"""

#: An oscillatory case of 40 spheres: 3 cycles of 3142 steps (omega = 10, St = 0.1).
TINY_OS = """\
[system]
n_particles = 40
volume_fraction = 0.30
seed = 1

[flow]
type = "oscillatory"
strain_amplitude = 0.01
angular_frequency = 10.0
cycles = 3

[integrator]
type = "inertial"
dt = 2e-4

[output]
stress_samples_per_cycle = 50
frames_per_cycle = 4
checkpoint_interval = 1e9
"""


def write_sweep(tmp: Path, grid: str = "", zip_: str = "", base: str = TINY_SS, name: str = "sweep",
                extra_base: str = "") -> Path:
    """Write ``tmp/case.toml`` and ``tmp/<name>.toml``; returns the sweep file."""
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "case.toml").write_text(base + extra_base)
    text = 'base = "case.toml"\n'
    if grid:
        text += "[grid]\n" + grid + "\n"
    if zip_:
        text += "[zip]\n" + zip_ + "\n"
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


#: A steady-shear case that takes about 2 s (125 000 steps of 40 spheres), checkpointed every
#: 0.2 s wall: long enough to be killed mid-case, after a checkpoint.
FAULT_SS = TINY_SS.replace("strain = 0.004", "strain = 0.25").replace(
    "stress_samples_per_unit_strain = 25000", "stress_samples_per_unit_strain = 400").replace(
    "frames_per_unit_strain = 1000", "frames_per_unit_strain = 40").replace(
    "checkpoint_interval = 1e9", "checkpoint_interval = 0.2")


def stoppable_task(marker_dir: str, seconds: float, cooperative: bool = True) -> tuple[str, int]:
    """A stand-in for a case in a dask worker: polls the worker's stop flag like the engine.

    Writes ``started-<pid>`` at the start and ``stopped-<pid>`` (holding the reason) when it
    stops early. Sent to the workers by value (``cloudpickle.register_pickle_by_value``).
    """
    import os
    import time
    from pathlib import Path

    from rheodem.sweep.worker_signals import plugin_of_current_worker

    plugin = plugin_of_current_worker()
    marker = Path(marker_dir)
    plugin.case_started(cooperative)
    try:
        (marker / f"started-{os.getpid()}").write_text("")
        t0 = time.time()
        while time.time() - t0 < seconds:
            if cooperative and plugin.stop.requested:
                time.sleep(0.3)  # "checkpoint"
                (marker / f"stopped-{os.getpid()}").write_text(plugin.stop.requested)
                return "interrupted", os.getpid()
            time.sleep(0.02)
        return "done", os.getpid()
    finally:
        plugin.case_finished(cooperative)
