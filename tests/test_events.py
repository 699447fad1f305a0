"""scheme = "heun_events": pairs held over a step, cutoff crossings located and corrected.

The lubrication of a pair switches on at h = h_out: its relative normal velocity changes by
a factor of ~4 there, so any step that straddles the crossing integrates a jump. Plain Heun
does that to first order; the corrected scheme must do much better at the same step, and
converge."""

from __future__ import annotations

import numpy as np
import pytest

from rheodem.model.box import Box
from rheodem.config import resolve_config
from rheodem.integrators.overdamped.assembly import (S_FREE, S_LUB, S_REP, pair_scratch, pair_status, prepare_step,
                                                     right_hand_side)
from rheodem.integrators.overdamped.crossings import find_crossings as _crossings
from rheodem.model.packing import Packing
from rheodem.simulation import Simulation
from rheodem.model.system import System

NO_STATUS = np.zeros(0, np.int8)


def _two_spheres(scheme: str, dt: float, strain: float = 6.0) -> np.ndarray:
    """Two equal spheres in steady shear (rate 1): j starts 3 a upstream and 2.1 a above i, the
    flow carries it past i; the gap closes to ~0.1 and opens again, crossing h_out = 0.2 twice.
    Returns the final separation r_j - r_i (unwrapped)."""
    cfg = resolve_config({
        "system": {"n_particles": 2, "volume_fraction": 0.01},
        "flow": {"type": "steady", "shear_rate": 1.0, "strain": strain},
        "contact": {"friction": 0.0},
        "integrator": {"type": "overdamped", "scheme": scheme, "adaptive": False, "dt": dt},
        "output": {"stress_samples_per_unit_strain": 10, "frames_per_unit_strain": 0}})
    sim = Simulation(cfg, "/tmp/rheodem-test-unused", quiet=True)
    pk = Packing(np.array([[10.0, 10.0, 10.0], [7.0, 12.1, 10.05]]), np.ones(2), Box(20.0, 20.0, 20.0), "two spheres")
    sim.system = System.from_config(cfg, pk)
    sim.integrator.system = sim.system
    st = sim.initial_state()
    sim.integrator.advance(st, sim.schedule.t_end, 10**8)
    assert sim.integrator.work()["cutoff_crossings"] == (2 if scheme == "heun_events" else 0)
    return st.unwrapped[1] - st.unwrapped[0]


@pytest.fixture(scope="module")
def two_sphere_reference():
    """Heun at tiny steps, Richardson-extrapolated (it is first order across the jumps)."""
    a, b = _two_spheres("heun", 1e-4), _two_spheres("heun", 2e-5)
    return b + (b - a) / 4.0


def test_crossing_correction_beats_plain_heun_and_converges(two_sphere_reference):
    ref = two_sphere_reference
    err = {}
    for dt in (0.05, 0.0125, 0.005):
        e = np.abs(_two_spheres("heun_events", dt) - ref).max()
        h = np.abs(_two_spheres("heun", dt) - ref).max()
        err[dt] = e
        assert e < h / 5.0, (dt, e, h)  # measured: 6x, 15x, 66x better
    assert err[0.005] < 2e-4 and err[0.0125] < err[0.05] / 5.0


def test_frozen_interactions_follow_the_flags(tmp_path):
    """A frozen solve uses the pairs flagged at the step start: a flagged pair past the cutoff
    keeps its (continued) lubrication and repulsion, an unflagged pair inside has none, and
    flags equal to the cutoff tests give exactly the unfrozen assembly."""
    cfg = resolve_config({"system": {"n_particles": 2, "volume_fraction": 0.01},
                          "flow": {"type": "steady", "shear_rate": 0.1, "strain": 1.0},
                          "repulsion": {"force": 0.5}})
    L = 20.0
    radius = np.ones(2)
    sys_ = System.from_config(cfg, Packing(np.array([[5.0, 5, 5], [7.15, 5, 5]]), radius, Box(L, L, L), "two"))
    pi, pj = np.array([0], np.int32), np.array([1], np.int32)
    xi, fric = np.zeros((1, 3)), np.zeros(1, np.int8)

    def assemble(gap, status, frozen):
        pos = np.array([[5.0, 5.0, 5.0], [7.0 + gap, 5.0, 5.0]])
        geo, mode, ft, _, _, _ = pair_scratch(1)
        prepare_step(pos, radius, sys_.species, sys_.coef, pi, pj, xi, fric, L, L, L, 0.0, 0.01, sys_.prm, geo, mode,
                     ft, status, frozen, True)
        b = np.zeros((2, 6))
        right_hand_side(pos, radius, pi, pj, geo, ft, sys_.prm, L, 0.1, 10.0, sys_.stokes_diag, b, status, frozen)
        return geo.copy(), b

    inside, outside = 0.15, 0.21
    g_free, b_free = assemble(inside, NO_STATUS, False)
    st = np.zeros(1, np.int8)
    pair_status(g_free, sys_.prm, st)
    assert st[0] == S_LUB | S_REP
    g_frozen, b_frozen = assemble(inside, st, True)
    assert np.array_equal(g_free, g_frozen) and np.array_equal(b_free, b_frozen)
    g_on, b_on = assemble(outside, st, True)  # flagged, now past the cutoff: continued
    g_off, b_off = assemble(outside, NO_STATUS, False)
    _, b_drag = assemble(outside, np.zeros(1, np.int8), True)  # no pair term: the drag of the flow only
    assert g_on[0, 7] > 0.0 and g_off[0, 7] == 0.0
    assert b_on[0, 0] - b_drag[0, 0] < 0.0  # the repulsion pushes i away from j (-x)
    assert np.array_equal(b_off, b_drag)
    g_none, b_none = assemble(inside, np.zeros(1, np.int8), True)  # unflagged, inside: nothing
    _, b_drag_in = assemble(inside, np.zeros(1, np.int8), True)
    assert g_none[0, 7] == 0.0 and np.array_equal(b_none, b_drag_in) and not np.array_equal(b_free, b_none)
    free = np.array([S_FREE | S_LUB | S_REP], np.int8)  # S_FREE: follows the gap at every stage
    g_fr, _ = assemble(outside, free, True)
    assert g_fr[0, 7] == 0.0


def test_crossing_fraction_and_weights():
    """theta from the gaps at the step start and end, linearly; weights 1 - theta on both
    particles of the pair; a pair flagged S_FREE is recorded as crossed but not corrected."""
    prm = resolve_config({})
    from rheodem.model.system import pair_parameters

    p = pair_parameters(prm)
    L = 20.0
    radius = np.ones(3)
    pos = np.array([[5.0, 5.0, 5.0], [7.1, 5.0, 5.0], [5.0, 7.25, 5.0]])  # gaps 0.1 and 0.25
    pi, pj = np.array([0, 0], np.int32), np.array([1, 2], np.int32)
    status = np.array([0, S_LUB], np.int8)  # pair 0 entered (was out at 0.3), pair 1 left (was in at 0.15)
    h0 = np.array([0.3, 0.15])
    ws, wc, tog = np.zeros(3), np.zeros(3), np.zeros(2, np.int8)
    n, total = _crossings(pos, radius, pi, pj, L, L, L, 0.0, p, status, h0, ws, wc, tog)
    assert n == 2 and list(tog) == [1, 1]
    theta0 = (0.2 - 0.3) / (0.1 - 0.3)   # 0.5
    theta1 = (0.2 - 0.15) / (0.25 - 0.15)  # 0.5
    assert ws[1] == pytest.approx(1 - theta0) and ws[2] == pytest.approx(1 - theta1)
    assert ws[0] == pytest.approx(2 - theta0 - theta1) and wc[0] == 2
    assert total == pytest.approx(2 - theta0 - theta1)
    status[1] |= S_FREE
    ws[:] = 0.0
    wc[:] = 0.0
    n, _ = _crossings(pos, radius, pi, pj, L, L, L, 0.0, p, status, h0, ws, wc, tog)
    assert n == 1 and list(tog) == [1, 1] and wc[2] == 0.0


def test_oscillatory_viscosity_matches_fine_heun_per_cycle(tmp_path):
    """Small dense OS case: per-cycle eta' of the default heun_events (dense output: the exact
    integrals over its steps) against Heun at a 10x tighter displacement bound (converged:
    halving it again changes eta' by 1e-6), sampled 1 000 times per cycle so that its
    trapezoid is its integral (at 50 samples per cycle the same reference is off by 6.0e-4,
    1.4e-4, 5.7e-4: the stress has a kink at every contact and cutoff event). Measured at 1/24
    of the steps: 3.0e-4, 2.1e-4, 3.4e-4 (2.0e-4, 9.3e-5, 1.4e-4 before the affine part of a
    step was made exact: differences of this size are what any change of the steps does to a
    cycle with events); with exact sample times and the trapezoid on 50 rows, as before dense
    output, 6.0e-4, 1.5e-4, 7.4e-5. Without the crossing correction the error is ~2e-3 per
    cycle."""
    base = {"system": {"n_particles": 80, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 11},
            "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "cycles": 3},
            "contact": {"friction": 0.5}, "repulsion": {"sr": 1e-2},
            "output": {"stress_samples_per_cycle": 50, "checkpoint_interval": 1e9}}
    fine = dict(base, integrator={"scheme": "heun", "max_displacement": 1e-4, "gap_fraction": 0.05,
                                  "cg_tolerance": 1e-10},
                output={"stress_samples_per_cycle": 1000, "checkpoint_interval": 1e9})
    events = dict(base, integrator={"scheme": "heun_events"})
    from rheodem import open_run

    eta = {}
    work = {}
    for name, raw in (("fine", fine), ("events", events)):
        sim = Simulation(resolve_config(raw), tmp_path / name, quiet=True)
        sim.run()
        eta[name] = open_run(tmp_path / name).cycles_frame()["eta_prime"].to_numpy()
        work[name] = sim.integrator.work()["steps"]
    assert sim.integrator.sample_times == "interpolated"
    rel = np.abs(eta["events"] / eta["fine"] - 1)
    assert rel.max() < 5e-4 and rel.mean() < 3.5e-4
    assert work["events"] < work["fine"] / 10
