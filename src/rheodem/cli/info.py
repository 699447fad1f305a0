"""``rheodem info DIR``: what a run is, how far it got, and whether a process is working on it.

The state line says ``running (pid ... on host, since ...)`` only while a live process
holds the run directory's lock (:mod:`rheodem.storage.runlock`); otherwise ``stopped (no live
process; last checkpoint at step N, t = ..., written ...)`` for a run whose ``run.json``
still says running (killed, crashed, preempted), or the recorded status
(``interrupted``, ``failed``) with the same note, or ``finished``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="describe a run directory and its progress")
    p.add_argument("dir", help="run directory")
    p.add_argument("--json", action="store_true", help="print run.json's summary as JSON")
    p.set_defaults(func=main)


def describe(run_dir: Path) -> dict:
    """Summary of a run directory (reads run.json, the lock and the checkpoint manifest,
    and counts the stress rows).

    ``status`` is what the run is now: ``"running"`` only while a live process holds the
    lock, ``"stopped"`` when run.json says running but no live process does, else
    run.json's status; ``recorded_status`` is run.json's; ``activity`` the one-line
    description (:func:`rheodem.storage.runlock.describe_activity`); ``lock`` the holder, if any.
    """
    from rheodem.storage.runlock import describe_activity, lock_status

    meta = json.loads((run_dir / "run.json").read_text())
    recorded = meta.get("status")
    lock = lock_status(run_dir)
    activity = describe_activity(run_dir, recorded)
    if lock.running:
        status = "running"
    elif recorded in (None, "running"):
        status = "stopped"
    else:
        status = recorded
    cfg = meta["config"]
    flow = cfg["flow"]
    integ = meta["integrator"]
    step = meta["progress"]["step"]
    t_now = meta["progress"]["t"]
    from rheodem.storage.checkpoint import CheckpointStore

    info = CheckpointStore(run_dir).peek()  # the newest generation that opens
    if info is not None and info.step is not None:
        step, t_now = info.step, info.time
    sched = meta["schedule"]
    segmented = "segments" in sched
    t_end = sched.get("t_end")
    unit_time = sched.get("time_per_cycle") or sched.get("time_per_unit_strain")
    rows = 0
    stress = run_dir / "stress.csv"
    if stress.exists():
        with stress.open("rb") as fh:  # binary: a damaged tail must not stop `info`
            rows = max(0, sum(1 for _ in fh) - 1)
    out = {
        "dir": str(run_dir),
        "status": status,
        "recorded_status": recorded,
        "activity": activity,
        "lock": None if not lock.held else {"host": lock.host, "pid": lock.pid, "owner": lock.owner,
                                            "started": lock.started, "alive": lock.alive,
                                            "heartbeat_age": lock.heartbeat_age, "reason": lock.reason},
        "resumable": meta.get("resumable"),
        "flow": flow["type"],
        "n_particles": meta["system"]["n_particles"],
        "volume_fraction": meta["system"]["volume_fraction"],
        "radii": meta["system"]["radii_species"],
        "packing": meta["system"].get("packing"),
        "configuration_axes": meta["system"].get("configuration_axes"),
        "integrator": integ["type"] + (f" ({integ['scheme']})" if "scheme" in integ else ""),
        "dt": integ.get("dt", "adaptive"),
        "stop": meta.get("stop"),
        "checkpoint_step": step,
        "checkpoint_time": t_now,
        "end_time": t_end,
        "fraction_done": (meta["progress"].get("fraction", 0.0) if segmented else t_now / t_end if t_end else 1.0),
        "stress_rows": rows,
        "groups": meta["groups"],
        "version": meta["rheodem_version"],
        "started": meta["started"],
        "finished": meta["finished"],
        "error": meta.get("error"),
    }
    if segmented:  # stress, reversal, sequence: progress as run.json last recorded it
        out["segments"] = sched["segments"]
        out["segment"] = meta["progress"].get("segment", 0)
        out["strain_done"] = meta["progress"].get("strain", 0.0)
        out["strain"] = sum(s["strain"] for s in sched["segments"]) if all(
            s.get("strain") is not None for s in sched["segments"]) else None
        out["shear_rate"] = flow.get("shear_rate")
        out["shear_stress"] = flow.get("shear_stress")
    elif flow["type"] == "oscillatory":
        out["cycles_done"] = t_now / unit_time
        out["cycles"] = flow["cycles"]
        out["strain_amplitude"] = flow["strain_amplitude"]
        out["angular_frequency"] = flow["angular_frequency"]
    else:
        out["strain_done"] = t_now / unit_time
        out["strain"] = flow["strain"]
        out["shear_rate"] = flow["shear_rate"]
    return out


def main(args: argparse.Namespace) -> int:
    run_dir = Path(args.dir)
    if not (run_dir / "run.json").exists():
        print(f"rheodem info: {run_dir} is not a run directory (no run.json)", file=sys.stderr)
        return 1
    try:
        d = describe(run_dir)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"rheodem info: cannot read {run_dir / 'run.json'} ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    g = d["groups"]
    print(f"run        {d['dir']}  [{d['status']}]  rheodem {d['version']}")
    print(f"state      {d['activity']}")
    print(f"system     N = {d['n_particles']}, phi = {d['volume_fraction']:.4f}, radii {d['radii']}")
    if d.get("configuration_axes"):  # a configuration file: which axis mapping was applied
        axes = d["configuration_axes"]
        src = d["packing"] or ""
        print(f"packing    {src}" + ("" if axes in src else f"; axes {axes}"))
    if "segments" in d:
        segs = d["segments"]
        what = ", ".join(f"{s['label']} ({s['control']} {s.get('shear_stress', s.get('shear_rate')):g}, "
                         + (f"strain {s['strain']:g})" if s["clock"] == "strain" or s.get("strain") is not None
                            else f"time {s['length']:g})") for s in segs)
        print(f"flow       {d['flow']}: {what}")
        total = "" if d["strain"] is None else f" of {d['strain']:g}"
        print(f"progress   segment {d['segment'] + 1} of {len(segs)}, strain {d['strain_done']:.4f}{total} "
              f"({100 * d['fraction_done']:.1f}%, as of the last run.json), {d['stress_rows']} stress rows")
    elif d["flow"] == "oscillatory":
        print(f"flow       oscillatory: gamma0 = {d['strain_amplitude']:g}, omega = {d['angular_frequency']:g}")
        print(f"progress   cycle {d['cycles_done']:.3f} of {d['cycles']:g} ({100 * d['fraction_done']:.1f}%), "
              f"{d['stress_rows']} stress rows")
    else:
        print(f"flow       steady: shear rate = {d['shear_rate']:g}")
        print(f"progress   strain {d['strain_done']:.4f} of {d['strain']:g} ({100 * d['fraction_done']:.1f}%), "
              f"{d['stress_rows']} stress rows")
    dt = d["dt"] if isinstance(d["dt"], str) else f"{d['dt']:.6g}"
    of = "" if d["end_time"] is None else f" of {d['end_time']:.6g}"
    print(f"integrator {d['integrator']}, dt = {dt}, checkpoint at step {d['checkpoint_step']} "
          f"(t = {d['checkpoint_time']:.6g}{of})")
    print(f"groups     St = {g['stokes_number']:.3g}, stiffness-scaled rate = {g['stiffness_scaled_rate']:.3g}, "
          f"Sr_repl = {g['sr_repl']}")
    stop = d.get("stop")
    if stop:
        if "cycle" in stop:
            where = f"cycle {stop['cycle']:.0f}" if stop["reason"] in ("steady", "absorbing", "cap", "end") else \
                f"cycle {stop['cycle']:.3f}"
        elif "segment" in stop:
            where = f"segment {stop['segment']:.3f}"
        else:
            where = f"strain {stop['strain']:.4g}"
        if "step" in stop:
            where += f" (step {stop['step']}, t = {stop['t']:.6g})"
        why = {"steady": "steady state reached (drift test over the last "
                         f"{stop.get('window')} {'cycles' if 'cycle' in stop else 'units of strain'}, and against the "
                         "window ending at about half the run)",
               "absorbing": "absorbing state: no pair in range and no contact at any step of the last cycle "
                            "(every later cycle is the same; eta' = 1 + 2.5 phi exactly)",
               "cap": "reached the cap without a steady state", "end": "reached the end",
               "signal": f"interrupted by {stop.get('signal')}; continue with --resume",
               "request": f"stop requested ({stop.get('request')}); continue with --resume",
               "stop_at_step": "stopped at the requested step; continue with --resume"}.get(stop["reason"],
                                                                                           stop["reason"])
        print(f"stopped    at {where}: {why}")
        dr = stop.get("drift")
        if stop["reason"] == "steady" and dr and dr.get("drift") is not None:
            unit = dr.get("unit", "cycle")
            tau = dr.get("tau_lower_bound")
            print(f"           drift {dr['drift']:+.3g} ± {dr['drift_err']:.2g} per {unit} "
                  f"(|drift| < {dr['drift_bound']:.3g} at {100 * dr['level']:.1f} %): a relaxation to 1 + 2.5 phi "
                  f"would take > {'inf' if tau is None else f'{tau:.3g}'} {unit}s; a slower one cannot be excluded")
    print(f"started    {d['started']}   finished {d['finished']}")
    if d["error"]:
        print(f"error      {d['error']}")
    return 0
