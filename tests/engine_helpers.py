"""Small configurations for engine tests."""

from __future__ import annotations

from rheodem.config import resolve_config


def small_config(**sections) -> dict:
    """A resolved configuration of a small fast case, with section overrides."""
    raw = {
        "system": {"n_particles": 60, "volume_fraction": 0.30, "size_ratio": 1.4, "seed": 7},
        "flow": {"type": "steady", "shear_rate": 0.01, "strain": 0.004},
        "integrator": {"type": "inertial", "dt": 2e-4},
        "output": {"stress_samples_per_unit_strain": 25000, "frames_per_unit_strain": 1000,
                   "checkpoint_interval": 1e9},
    }
    for name, values in sections.items():
        if name == "flow" and values.get("type") == "oscillatory":
            raw["flow"] = dict(values)
        else:
            raw.setdefault(name, {}).update(values)
    return resolve_config(raw)


def lubrication_approach_time(h0: float, h1: float, force: float, a: float = 1.0) -> float:
    """Quasi-static time for two equal spheres (Stokes drag + leading-order X_A lubrication),
    pushed together by +-force along n, to close the gap from h0 to h1 (h > h_in):
    dh/dt = -2 F / (6 pi a + 2 X_A(h)), X_A = a [R1 a/h + R2 ln(a/h)] (delta = h/a)."""
    import numpy as np

    r1 = 6 * np.pi * 0.25
    r2 = 6 * np.pi * 9 / 40

    def prim(h):  # integral of (6 pi a + 2 X_A) dh
        return 6 * np.pi * a * h + 2 * a * (r1 * a * np.log(h) + r2 * (h * np.log(a / h) + h))

    return (prim(h0) - prim(h1)) / (2 * force)
