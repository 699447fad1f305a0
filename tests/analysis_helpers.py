"""Synthetic run directories in the format of docs/OUTPUTS.md, for the analysis tests.

``stress.csv`` rows come from a known signal; ``trajectory.gsd`` frames are
hand-built configurations written with :class:`gsd.hoomd.Frame` exactly as the
engine does (centred tilted-cell positions, float64 copies in the log, radii as
diameters, scalar ``log/rheodem/*`` entries).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import gsd.hoomd
import numpy as np

from rheodem.model.box import Box

CONTRIBUTIONS = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")
STRESS_COLUMNS = (["step", "t", "strain", "strain_total", "rate", "sxx", "syy", "szz", "sxy", "sxz", "syz"]
                  + [f"sxy_{c}" for c in CONTRIBUTIONS]
                  + ["n_pairs", "n_contacts", "n_frictional", "mean_overlap", "max_overlap"])


@dataclass
class FrameSpec:
    """A hand-built frame: positions in the rheodem frame [0, L) (or any LE image)."""

    positions: np.ndarray
    radii: np.ndarray
    strain: float
    time: float = 0.0
    strain_total: float = 0.0
    rate: float = 0.0
    cycle: float = 0.0
    unwrapped: np.ndarray | None = None


@dataclass
class RunSpec:
    flow: str = "oscillatory"
    shear_rate: float = 0.01
    strain_amplitude: float = 0.1
    angular_frequency: float = 0.1
    cycles: float = 20.0
    box: tuple[float, float, float] = (10.0, 10.0, 10.0)
    n_particles: int = 2
    hamaker: float | None = None
    epsilon: float = 0.1
    sr_repl: float | None = None
    extra_config: dict = field(default_factory=dict)


def run_json(spec: RunSpec) -> dict:
    flow = {"type": spec.flow, "shear_rate": None, "strain": None, "strain_amplitude": None,
            "angular_frequency": None, "cycles": None, "zero_velocity_plane": "center"}
    if spec.flow == "steady":
        flow.update(shear_rate=spec.shear_rate, strain=10.0)
        ref = spec.shear_rate
    else:
        flow.update(strain_amplitude=spec.strain_amplitude, angular_frequency=spec.angular_frequency,
                    cycles=spec.cycles)
        ref = spec.strain_amplitude * spec.angular_frequency
    config = {"flow": flow, "groups": {"sr_prefactor": 1e-3}, **spec.extra_config}
    if spec.hamaker is not None:
        config["attraction"] = {"hamaker": spec.hamaker, "epsilon": spec.epsilon, "cutoff": 0.2}
    if spec.sr_repl is not None:
        config["repulsion"] = {"sr": spec.sr_repl, "force": 6 * math.pi * 1e-3 * ref / spec.sr_repl,
                               "debye_length": 0.05, "cutoff": 0.2}
    lx, ly, lz = spec.box
    return {
        "rheodem_version": "0.1.0", "config": config, "config_path": "synthetic.toml", "seed": 1,
        "groups": {"stokes_number": 1e-2, "stiffness_scaled_rate": 1e-4, "friction_scaled_rate": None,
                   "sr_repl": spec.sr_repl, "repulsion_force": None,
                   "attraction_force_at_contact": (None if spec.hamaker is None
                                                   else spec.hamaker / (12 * spec.epsilon**2)),
                   "reference_rate": ref, "sr_prefactor": 1e-3},
        "system": {"n_particles": spec.n_particles, "box": [lx, ly, lz], "volume_fraction": 0.4,
                   "radii_species": [1.0], "n_per_species": [spec.n_particles]},
        "integrator": {"type": "inertial", "dt": 2e-4}, "sampling": {},
        "started": "2026-12-14T00:00:00Z", "finished": "2026-12-14T00:01:00Z", "status": "finished",
        "warnings": [],
    }


def os_stress_rows(gamma0: float, omega: float, cycles: int, eta1: float, eta2: float, *,
                   samples_per_cycle: int = 100, noise: float = 0.0, i3: float = 0.0,
                   shares: dict[str, float] | None = None, jitter: float = 0.0,
                   rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """Stress rows of an OS signal sxy = g0 w (eta1 cos wt + eta2 sin wt) + I3 cos 3wt + noise.

    ``shares`` splits the deterministic part of sxy among contributions (fractions of
    the total, summing to 1); noise goes to lubrication. ``jitter`` perturbs sample
    times (fraction of the spacing), keeping samples at every cycle start.
    """
    rng = rng or np.random.default_rng(0)
    period = 2 * math.pi / omega
    n = cycles * samples_per_cycle + 1
    k = np.arange(n, dtype=np.float64)
    if jitter:
        inner = (k % samples_per_cycle) != 0
        k = k + inner * rng.uniform(-jitter, jitter, size=n)
    t = k * period / samples_per_cycle
    rate = gamma0 * omega * np.cos(omega * t)
    base = gamma0 * omega * (eta1 * np.cos(omega * t) + eta2 * np.sin(omega * t))
    harm = i3 * np.cos(3 * omega * t)
    eps = noise * rng.normal(size=n)
    shares = shares or {"stokes": 0.3, "lubrication": 0.7}
    cols = _common(t, gamma0 * np.sin(omega * t), _os_total(t, gamma0, omega), rate)
    for c in CONTRIBUTIONS:
        cols[f"sxy_{c}"] = shares.get(c, 0.0) * (base + harm)
    cols["sxy_lubrication"] = cols["sxy_lubrication"] + eps
    cols["sxy"] = base + harm + eps
    return cols


def _os_total(t: np.ndarray, gamma0: float, omega: float) -> np.ndarray:
    """Accumulated strain int |gamma_dot| dt of gamma0 sin(wt)."""
    phase = omega * t
    quarter = np.floor(phase / (math.pi / 2))
    rem = phase - quarter * math.pi / 2
    part = np.where(quarter % 2 == 0, np.sin(rem), 1.0 - np.cos(rem))
    return gamma0 * (quarter + part)


def _common(t, strain, strain_total, rate) -> dict[str, np.ndarray]:
    n = t.size
    cols = {c: np.zeros(n) for c in STRESS_COLUMNS}
    cols["step"] = np.arange(n, dtype=np.float64)
    cols["t"], cols["strain"], cols["strain_total"], cols["rate"] = t, strain, strain_total, rate
    cols["n_pairs"] = np.full(n, 10.0)
    return cols


def ss_stress_rows(rate: float, strain: float, eta: float, *, samples_per_unit_strain: int = 100,
                   noise: float = 0.0, phi: float = 0.8, transient: float = 0.0, tau: float = 0.5,
                   shares: dict[str, float] | None = None, n1: float = -0.5, n2: float = -1.0,
                   pressure: float = 3.0, rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """Steady shear rows: sxy/rate = eta + transient exp(-strain/tau) + AR(1) noise (in eta units).

    N1, N2 and the particle pressure are set to ``n1, n2, pressure`` times the rate.
    """
    rng = rng or np.random.default_rng(0)
    n = int(strain * samples_per_unit_strain) + 1
    g = np.linspace(0.0, strain, n)
    t = g / rate
    e = np.zeros(n)
    w = rng.normal(size=n) * noise * math.sqrt(1 - phi**2)
    for k in range(1, n):
        e[k] = phi * e[k - 1] + w[k]
    visc = eta + transient * np.exp(-g / tau) + e
    cols = _common(t, g, g, np.full(n, rate))
    sxy = visc * rate
    shares = shares or {"stokes": 0.2, "lubrication": 0.5, "contact_normal": 0.3}
    for c in CONTRIBUTIONS:
        cols[f"sxy_{c}"] = shares.get(c, 0.0) * sxy
    cols["sxy"] = sxy
    # N1 = sxx - syy, N2 = syy - szz, Pi = -(sxx + syy + szz)/3
    syy = np.full(n, 0.0)
    sxx = syy + n1 * rate
    szz = syy - n2 * rate
    shift = -pressure * rate - (sxx + syy + szz) / 3.0
    cols["sxx"], cols["syy"], cols["szz"] = sxx + shift, syy + shift, szz + shift
    return cols


def write_stress_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    names = list(cols)
    data = np.column_stack([cols[c] for c in names])
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        np.savetxt(f, data, delimiter=",", fmt="%.17g")


def write_gsd(path: Path, box: Box, frames: list[FrameSpec]) -> None:
    """Frames in the engine's GSD layout (docs/OUTPUTS.md)."""
    with gsd.hoomd.open(str(path), "w") as traj:
        for fr in frames:
            gbox, p = box.to_gsd(np.asarray(fr.positions, dtype=np.float64), fr.strain)
            f = gsd.hoomd.Frame()
            f.configuration.box = gbox
            n = p.shape[0]
            f.particles.N = n
            radii = np.asarray(fr.radii, dtype=np.float64)
            species = sorted(set(np.round(radii, 12)))
            f.particles.types = [chr(ord("A") + k) for k in range(len(species))]
            f.particles.typeid = np.searchsorted(species, np.round(radii, 12)).astype(np.uint32)
            f.particles.position = p.astype(np.float32)
            f.particles.diameter = (2 * radii).astype(np.float32)
            f.particles.velocity = np.zeros((n, 3), np.float32)
            unw = fr.positions if fr.unwrapped is None else fr.unwrapped
            f.log = {
                "particles/position64": p,
                "particles/angular_velocity": np.zeros((n, 3)),
                "particles/unwrapped_position": np.asarray(unw, dtype=np.float64),
                "rheodem/time": np.array([fr.time]),
                "rheodem/strain": np.array([fr.strain]),
                "rheodem/strain_total": np.array([fr.strain_total]),
                "rheodem/rate": np.array([fr.rate]),
                "rheodem/cycle": np.array([fr.cycle]),
            }
            traj.append(f)


def write_run(path: Path, spec: RunSpec, cols: dict[str, np.ndarray],
              frames: list[FrameSpec] | None = None) -> Path:
    """Write run.json, stress.csv (and trajectory.gsd when frames are given) into ``path``."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    meta = run_json(spec)
    if frames:
        radii = np.asarray(frames[0].radii, dtype=np.float64)
        species, counts = np.unique(radii, return_counts=True)
        meta["system"].update(n_particles=int(radii.size), radii_species=species.tolist(),
                              n_per_species=counts.tolist())
    (path / "run.json").write_text(json.dumps(meta, indent=1))
    write_stress_csv(path / "stress.csv", cols)
    if frames:
        write_gsd(path / "trajectory.gsd", Box(*spec.box), frames)
    return path


def random_packing(n: int, phi: float, rng: np.random.Generator, radius: float = 1.0):
    """Non-overlapping spheres on a jittered simple-cubic lattice: (positions, radii, box)."""
    vol = n * 4.0 / 3.0 * math.pi * radius**3 / phi
    length = vol ** (1.0 / 3.0)
    m = int(math.ceil(n ** (1.0 / 3.0)))
    spacing = length / m
    grid = np.stack(np.meshgrid(*(np.arange(m),) * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    jitter = max(0.0, 0.5 * (spacing - 2 * radius) - 0.01)
    pos = (grid + 0.5) * spacing + rng.uniform(-jitter, jitter, size=(n, 3))
    return pos, np.full(n, radius), Box(length, length, length)
