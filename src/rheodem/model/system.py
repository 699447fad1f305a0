"""The particle system of a run: what does not change in time.

Radii and species, the box, the lubrication coefficient table, the pair-force
parameter vector handed to the kernels, the Stokes drag coefficients and the
neighbour-list settings. Built once from the resolved configuration and the initial
packing; the time-dependent arrays live in :class:`rheodem.model.state.State`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rheodem.errors import SimulationError
from rheodem.model.box import Box
from rheodem.model.forces.lubrication import coefficient_table
from rheodem.model.forces.pairs import (N_PARAMS, P_A1, P_ATT_CUT, P_EPS, P_F_CL, P_F_R, P_FRICTIONAL, P_GAMMA_N,
                                        P_H_IN, P_H_OUT, P_HAMAKER, P_KAPPA, P_KN, P_KT, P_MU_C, P_REACH, P_REP_CUT)
from rheodem.model.forces.repulsion import repulsion_force
from rheodem.model.packing import Packing, random_packing, read_configuration
from rheodem.sections import Config, as_config


def pair_parameters(cfg: Config | dict[str, Any]) -> np.ndarray:
    """The kernels' parameter vector (layout ``rheodem.model.forces.pairs.P_*``) of a resolved
    configuration: lubrication cutoffs, contact springs and friction, repulsion and
    attraction, and the interaction reach ``max(h_out, cutoffs)``.

    Reads ``[lubrication]``, ``[contact]``, ``[repulsion]`` (and, for F_r from Sr_repl, the
    reference rate of ``[flow]`` and ``[groups] sr_prefactor``), ``[attraction]``."""
    config = as_config(cfg)
    prm = np.zeros(N_PARAMS)
    lub, con = config.lubrication, config.contact
    prm[P_H_IN] = lub.inner_cutoff
    prm[P_H_OUT] = lub.outer_cutoff
    prm[P_KN] = con.kn
    prm[P_KT] = con.kt
    prm[P_MU_C] = con.friction
    prm[P_F_CL] = con.critical_load
    prm[P_GAMMA_N] = con.normal_damping
    prm[P_FRICTIONAL] = 1.0 if (con.kt > 0 and con.friction > 0) else 0.0
    reach = lub.outer_cutoff
    rep, att = config.repulsion, config.attraction
    if rep is not None:
        prm[P_F_R] = repulsion_force(config)
        prm[P_KAPPA] = 1.0 / rep.debye_length
        prm[P_REP_CUT] = rep.cutoff
        reach = max(reach, rep.cutoff)
    if att is not None:
        prm[P_HAMAKER] = att.hamaker
        prm[P_EPS] = att.epsilon
        prm[P_ATT_CUT] = att.cutoff
        reach = max(reach, att.cutoff)
    prm[P_REACH] = reach
    prm[P_A1] = 1.0
    return prm


#: Axis convention applied to a configuration file when ``[system] configuration_axes`` is not given.
DEFAULT_AXES = "hlgd"


def configuration_axes(cfg: Config | dict[str, Any]) -> tuple[str, bool]:
    """``(convention applied to the configuration file, whether it was given)`` (``[system]``)."""
    given = as_config(cfg).system.configuration_axes
    return (given, True) if given is not None else (DEFAULT_AXES, False)


def initial_packing(cfg: Config | dict[str, Any]) -> Packing:
    """The initial configuration: the file of ``[system] configuration`` or a random packing."""
    config = as_config(cfg)
    sysc = config.system
    if sysc.configuration:
        return read_configuration(sysc.configuration, configuration_axes(config)[0])
    return random_packing(sysc.n_particles, sysc.volume_fraction, sysc.size_ratio, sysc.large_volume_share,
                          sysc.seed)


@dataclass
class System:
    """Static arrays and settings of a run (code units: a_min = 1, mu_f = 1).

    Attributes:
        box: Lees–Edwards box.
        radius: (N,) radii [a]; species: (N,) int64 index into ``species_radii``.
        coef: (S, S, 8) lubrication coefficient table.
        prm: pair-force parameter vector (:func:`pair_parameters`).
        stokes_diag: (N, 6) Stokes drag coefficients (6 pi a, 6 pi a, 6 pi a, 8 pi a^3 x 3).
        reach: largest interacting gap [a]; skin: Verlet skin [a].
        phi: volume fraction; y0: height where the undisturbed flow vanishes [a].
        packing: the initial configuration.
    """

    box: Box
    radius: np.ndarray
    species: np.ndarray
    species_radii: np.ndarray
    coef: np.ndarray
    prm: np.ndarray
    stokes_diag: np.ndarray
    reach: float
    skin: float
    phi: float
    y0: float
    packing: Packing

    @property
    def n(self) -> int:
        return int(self.radius.shape[0])

    @classmethod
    def from_config(cls, cfg: Config | dict[str, Any], packing: Packing | None = None) -> "System":
        """The system of a resolved configuration (``[system]``, the pair parameters,
        ``[flow] zero_velocity_plane``, ``[neighbors] skin``) on ``packing`` (default: the
        configuration's initial packing)."""
        config = as_config(cfg)
        packing = packing if packing is not None else initial_packing(config)
        radii = np.ascontiguousarray(packing.radii, dtype=np.float64)
        species_radii, species = np.unique(np.round(radii, 12), return_inverse=True)
        sd = np.empty((len(radii), 6))
        sd[:, :3] = (6.0 * np.pi * radii)[:, None]
        sd[:, 3:] = (8.0 * np.pi * radii**3)[:, None]
        prm = pair_parameters(config)
        box = packing.box
        y0 = 0.5 * box.ly if config.flow.zero_velocity_plane == "center" else 0.0
        system = cls(box=box, radius=radii, species=species.astype(np.int64), species_radii=species_radii,
                     coef=coefficient_table(species_radii), prm=prm, stokes_diag=sd, reach=float(prm[P_REACH]),
                     skin=float(config.neighbors.skin), phi=packing.volume_fraction, y0=y0, packing=packing)
        system.check_box()
        return system

    @property
    def list_radius_max(self) -> float:
        """Largest centre distance kept in the Verlet list [a]."""
        return 2.0 * float(self.radius.max()) + self.reach + self.skin

    def check_box(self) -> None:
        """The minimum image must be unique for the list radius at the largest tilt (1/2)."""
        r_list = self.list_radius_max
        tilt = self.box.lx / (2.0 * self.box.ly)
        need = 2.0 * r_list * math.sqrt(1.0 + tilt * tilt)
        edge = min(self.box.lx, self.box.ly, self.box.lz)
        if edge <= need:
            raise SimulationError(
                f"system: box edge {edge:.3g} must exceed {need:.3g} (twice the neighbour-list radius "
                f"{r_list:.3g} at the largest tilt): use more particles or a smaller [neighbors] skin")
