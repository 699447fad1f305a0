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
