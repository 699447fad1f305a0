"""The layouts the overdamped kernels share and the landing of steps on the schedule.

- the step-control vector ``ctl`` (``C_*``, built by
  :meth:`..integrator.OverdampedIntegrator._control`), the work counters (``W_*``) and the
  segment vector (``SEG_*``) of every overdamped scheme;
- :func:`clip_target` / :func:`on_sample_time`: the next time a step must land on (sample,
  frame, end) and whether a time is a sample time, on a grid from 0 or from a segment's start
  (:func:`clip_target_from`, :func:`on_sample_from`; the clock is a time, or an accumulated
  strain for a strain-limited segment under imposed stress).
"""

from __future__ import annotations

import numba as nb
import numpy as np

# step-control vector of the kernels (layout shared by every overdamped scheme)
# (C_THREADS: the run's thread count; the pair kernels take their threaded paths above one)
# (C_LAND: heun_events with dense output, ``[output] sample_times = "interpolated"``: the spacing
# of the times steps land on -- cycle starts (OS), units of strain (SS) -- instead of every
# sample time, 0 otherwise)
C_DISP, C_GAP, C_STRAIN, C_DT_MAX, C_DT_MIN, C_RTOL, C_MAXITER, C_HEUN, C_TOL, C_GAPTOL, C_THREADS = range(11)
C_LAND = 11
N_CTL = 12
# work counters accumulated by the kernels (the last three: imposed stress on a strain clock:
# steps that landed on a sample strain, the extra solve pairs that took, and the largest
# relative difference between the landing step and the step the springs were implicit over)
W_STEPS, W_SOLVES, W_ITERS, W_RESID, W_REBUILDS, W_VIOL, W_REJECTED, W_CROSSINGS, W_RESOLVES = range(9)
W_LANDINGS, W_LAND_SOLVES, W_LAND_MISMATCH = 9, 10, 11
N_WORK = 12
# segment vector of the kernel: its clock (0 time, 1 accumulated strain), the clock value at its
# start, and whether its end is always sampled (a protocol segment; a steady or oscillatory run
# samples its end only when it falls on the grid)
SEG_CLOCK, SEG_C0, SEG_END_SAMPLE = 0, 1, 2
N_SEG = 3


@nb.njit(cache=True)
def landing_tolerance(sample_dt, t, t_stop, t_end):
    """How close a step must come to a time to have landed on it: 1e-12 of a sample interval,
    and at least 8 ulps of the largest time of the call. At t ~ 1e5 (omega ~ 0.01, ~100 cycles)
    an ulp, 1.5e-11, exceeds 1e-12 of a sample interval of ~7: a step meant to land on a cycle
    start missed it by an ulp, so the sample there and the cycle's stroboscopic row were lost
    and the kernel ran on to the next sample (a sixth of the cycles of the threshold study's
    long runs past cycle 95)."""
    big = abs(t)
    if np.isfinite(t_stop) and abs(t_stop) > big:
        big = abs(t_stop)
    if np.isfinite(t_end) and abs(t_end) > big:
        big = abs(t_end)
    e = 1e-12 * sample_dt
    u = 8.0 * 2.220446049250313e-16 * big
    return e if e > u else u


@nb.njit(cache=True, inline="always")
def clip_target(t, sample_dt, frame_dt, t_end, eps_t):
    """The next time a step must land on: the next sample, frame or the end after ``t``."""
    k_s = np.floor(t / sample_dt + 1e-9)
    target = (k_s + 1) * sample_dt
    if abs(t - target) <= eps_t:
        target += sample_dt
    if frame_dt > 0.0:
        t_frame = (np.floor(t / frame_dt + 1e-9) + 1) * frame_dt
        if t_frame < target:
            target = t_frame
    if t_end < target:
        target = t_end
    return target


@nb.njit(cache=True, inline="always")
def on_sample_time(t, sample_dt, eps_t):
    k_s = np.floor(t / sample_dt + 1e-9)
    return abs(t - k_s * sample_dt) <= eps_t or abs(t - (k_s + 1) * sample_dt) <= eps_t


@nb.njit(cache=True, inline="always")
def clip_target_from(c, c0, sample_dt, frame_dt, c_end, eps_t):
    """:func:`clip_target` on a grid that starts at ``c0`` (a segment's start; 0 for a run of one
    segment, where it is the same arithmetic)."""
    if c0 == 0.0:
        return clip_target(c, sample_dt, frame_dt, c_end, eps_t)
    return c0 + clip_target(c - c0, sample_dt, frame_dt, c_end - c0, eps_t)


@nb.njit(cache=True, inline="always")
def on_sample_from(c, c0, sample_dt, eps_t):
    if c0 == 0.0:
        return on_sample_time(c, sample_dt, eps_t)
    return on_sample_time(c - c0, sample_dt, eps_t)


@nb.njit(cache=True)
def radius_range(radius):
    amin = 1e300
    amax = 0.0
    for i in range(radius.shape[0]):
        if radius[i] > amax:
            amax = radius[i]
        if radius[i] < amin:
            amin = radius[i]
    return amin, amax


@nb.njit(cache=True, inline="always")
def count_solve(work, it, res):
    """Book one CG solve in the work counters: iterations and the largest final residual."""
    work[W_SOLVES] += 1
    work[W_ITERS] += it
    if res > work[W_RESID]:
        work[W_RESID] = res
