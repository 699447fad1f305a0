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
