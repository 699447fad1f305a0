"""Fabricated sweep cases with long oscillatory stress logs (no engine run needed).

The files follow docs/OUTPUTS.md and what the engine writes (``run.json`` shaped like a
real one, ``stress.csv`` with the engine's header and columns, ``case.json`` as
:func:`rheodem.sweep.execute.prepare_case` writes it). The per-cycle signal is known:
in cycle k (1-based) ``sxy = g0 w (eta1_k cos wt + eta2 sin wt) + noise`` with
``eta1_k = eta_inf + delta exp(-(k/tau)^stretch)``, split among the contributions.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np

CONTRIBUTIONS = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")
#: The header of the engine's stress.csv (rheodem.observers.stress_log.SUMMARY_COLUMNS).
STRESS_COLUMNS = (["step", "t", "strain", "strain_total", "rate", "sxx", "syy", "szz", "sxy", "sxz", "syz"]
                  + [f"sxy_{c}" for c in CONTRIBUTIONS]
                  + ["n_pairs", "n_contacts", "n_frictional", "mean_overlap", "max_overlap"])
#: What completes the torn last row written by ``write_stress(..., torn_tail=True)``.
TORN_REST = ",0" * (len(STRESS_COLUMNS) - 3) + "\n"
SHARES = {"stokes": 0.25, "lubrication": 0.55, "contact_normal": 0.12, "contact_tangential": 0.05,
          "repulsion": 0.02, "attraction": 0.01}


def os_config(g0: float = 0.1, omega: float = 0.1, cycles: float = 40.0, size_ratio: float = 1.4,
              sr_repl: float = 1.0, hamaker: float | None = None, samples_per_cycle: int = 100,
              seed: int = 1) -> dict:
    """A resolved oscillatory configuration, as in case.json / run.json."""
    cfg = {
        "system": {"n_particles": 500, "volume_fraction": 0.4, "size_ratio": size_ratio, "large_volume_share": 0.5,
                   "seed": seed, "configuration": None, "configuration_axes": "yzx"},
        "flow": {"type": "oscillatory", "shear_rate": None, "strain": None, "strain_amplitude": g0,
                 "angular_frequency": omega, "cycles": float(cycles), "zero_velocity_plane": "center"},
        "lubrication": {"inner_cutoff": 0.001, "outer_cutoff": 0.2},
        "contact": {"kn": 10000.0, "kt": 2857.1428571428573, "friction": 0.5, "critical_load": 0.0,
                    "normal_damping": 0.0},
        "repulsion": {"force": None, "sr": sr_repl, "debye_length": 0.05, "cutoff": 0.2},
        "integrator": {"type": "overdamped", "dt": 0.0002, "density": 1.0, "adaptive": True, "scheme": "auto"},
        "neighbors": {"skin": 0.3},
        "output": {"stress_samples_per_unit_strain": 100, "stress_samples_per_cycle": samples_per_cycle,
                   "frames_per_unit_strain": 1.0, "frames_per_cycle": 4, "checkpoint_interval": 60.0},
        "groups": {"sr_prefactor": 0.001},
    }
    if hamaker is not None:
        cfg["attraction"] = {"hamaker": hamaker, "epsilon": 0.1, "cutoff": 0.2}
    return cfg


def ss_config(rate: float = 0.01, strain: float = 2.0, sr_repl: float = 1.0, size_ratio: float = 1.4) -> dict:
    cfg = os_config(sr_repl=sr_repl, size_ratio=size_ratio)
    cfg["flow"] = {"type": "steady", "shear_rate": rate, "strain": strain, "strain_amplitude": None,
                   "angular_frequency": None, "cycles": None, "zero_velocity_plane": "center"}
    return cfg


def run_meta(config: dict, status: str = "finished", stop: dict | None = None) -> dict:
    """run.json of a case (the keys the engine writes; ``stop`` as the new engine will)."""
    flow = config["flow"]
    ref = flow["strain_amplitude"] * flow["angular_frequency"] if flow["type"] == "oscillatory" else flow["shear_rate"]
    b = 6 * math.pi * 1e-3
    rep = config.get("repulsion")
    fr = b * ref / rep["sr"] if rep else None
    att = config.get("attraction")
    meta = {
        "rheodem_version": "0.1.0", "status": status, "error": None, "config_path": "case.json",
        "config": copy.deepcopy(config), "seed": config["system"]["seed"],
        "groups": {"reference_rate": ref, "sr_prefactor": 0.001, "stokes_number": 0.0,
                   "stiffness_scaled_rate": 1e-6, "friction_scaled_rate": "inf", "repulsion_force": fr,
                   "sr_repl": None if rep is None else rep["sr"],
                   "attraction_force_at_contact": None if att is None else att["hamaker"] / (12 * 0.1**2),
                   "force_scale": b * ref},
        "system": {"n_particles": 500, "box": [20.0, 20.0, 20.0], "volume_fraction": 0.4,
                   "radii_species": [1.0, 1.4], "n_per_species": [366, 134]},
        "integrator": {"type": "overdamped", "adaptive": True},
        "sampling": {}, "started": "2026-12-14T00:00:00+00:00",
        "finished": "2026-12-14T01:00:00+00:00" if status == "finished" else None, "warnings": [],
    }
    if stop is not None:
        meta["stop"] = stop
    return meta


def os_transient_stress(g0: float, omega: float, n_cycles: int, eta_inf: float = 5.0, delta: float = 1.0,
                        tau: float = 10.0, stretch: float = 1.0, eta2: float = 0.3, samples_per_cycle: int = 100,
                        noise: float = 0.0, rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """Columns of a stress.csv: whole cycles 1..n_cycles with a relaxing eta' (see the module doc)."""
    rng = rng or np.random.default_rng(0)
    period = 2 * math.pi / omega
    m = n_cycles * samples_per_cycle + 1
    k = np.arange(m)
    t = k * (period / samples_per_cycle)
    cyc = np.minimum(k // samples_per_cycle, n_cycles - 1) + 1          # 1-based cycle of each sample
    eta1 = eta_inf + delta * np.exp(-((cyc / tau) ** stretch))
    base = g0 * omega * (eta1 * np.cos(omega * t) + eta2 * np.sin(omega * t))
    eps = noise * g0 * omega * rng.normal(size=m) if noise else np.zeros(m)
    cols = {c: np.zeros(m) for c in STRESS_COLUMNS}
    cols["step"] = k * 64.0
    cols["t"] = t
    cols["strain"] = g0 * np.sin(omega * t)
    cols["strain_total"] = g0 * omega * t * 2 / math.pi   # 4 g0 per cycle
    cols["rate"] = g0 * omega * np.cos(omega * t)
    for c in CONTRIBUTIONS:
        cols[f"sxy_{c}"] = SHARES[c] * base
    cols["sxy_lubrication"] = cols["sxy_lubrication"] + eps
    cols["sxy"] = base + eps
    cols["sxx"] = -3.0 * g0 * omega * np.ones(m)
    cols["syy"] = cols["szz"] = cols["sxx"]
    cols["n_pairs"] = np.full(m, 900.0)
    return cols


def ss_stress(rate: float, strain: float, eta: float, samples: int = 400, noise: float = 0.01,
              rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    rng = rng or np.random.default_rng(1)
    g = np.linspace(0.0, strain, samples + 1)
    t = g / rate
    visc = eta + noise * rng.normal(size=g.size)
    cols = {c: np.zeros(g.size) for c in STRESS_COLUMNS}
    cols["step"] = np.arange(g.size) * 10.0
    cols["t"], cols["strain"], cols["strain_total"], cols["rate"] = t, g, g, np.full(g.size, rate)
    for c in CONTRIBUTIONS:
        cols[f"sxy_{c}"] = SHARES[c] * visc * rate
    cols["sxy"] = visc * rate
    return cols


def write_stress(path: Path, cols: dict[str, np.ndarray], torn_tail: bool = False) -> None:
    """Write stress.csv with the engine's header; ``torn_tail`` appends half a row (a run writing)."""
    names = list(STRESS_COLUMNS)
    with path.open("w") as fh:
        fh.write(",".join(names) + "\n")
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
    except ImportError:
        data = np.column_stack([cols[c] for c in names])
        with path.open("a") as fh:
            np.savetxt(fh, data, delimiter=",", fmt="%.16g")
    else:
        table = pa.table({c: (pa.array(cols[c].astype(np.int64)) if c == "step" else pa.array(cols[c]))
                          for c in names})
        with path.open("ab") as fh:
            pcsv.write_csv(table, fh, write_options=pcsv.WriteOptions(include_header=False))
    if torn_tail:  # the first fields of the next row (``TORN_REST`` completes it)
        dt = cols["t"][-1] - cols["t"][-2]
        with path.open("a") as fh:
            fh.write(f"{int(cols['step'][-1]) + 64},{float(cols['t'][-1] + dt)!r},0.0")


def write_case(root: Path, case_hash: str, index: int, params: dict, config: dict,
               stress: dict[str, np.ndarray] | None, status: str = "finished", stop: dict | None = None,
               checkpoint: bool = False, torn_tail: bool = False, sweep: str = "sw") -> Path:
    """A case directory (case.json, run.json, stress.csv, optional checkpoint.npz)."""
    d = Path(root) / "cases" / case_hash
    d.mkdir(parents=True, exist_ok=True)
    (d / "case.json").write_text(json.dumps({"hash": case_hash, "index": index, "params": params, "config": config,
                                             "sweep": sweep, "sweep_file": None, "base": None}, indent=1))
    meta = run_meta(config, status, stop)
    if status == "failed":
        meta["error"] = "RuntimeError: non-finite state"
    (d / "run.json").write_text(json.dumps(meta, indent=1))
    if stress is not None:
        write_stress(d / "stress.csv", stress, torn_tail=torn_tail)
    if checkpoint:
        np.savez(d / "checkpoint.npz", step=np.array(1))
    return d


def write_sweep_json(root: Path, hashes: list[str], name: str = "sw") -> None:
    (Path(root) / "sweep.json").write_text(json.dumps(
        {"sweep": name, "cases": [{"hash": h, "index": k} for k, h in enumerate(hashes)]}))
