"""``rheodem experiment fit`` and ``rheodem experiment overlay`` (thin wrappers of
:mod:`rheodem.experiment.workflow`).

    rheodem experiment fit FILES... --solvent-viscosity X [--flow-curve FILE]
        [--column-map trios|anton-paar|MAP.json] [--map "Source name=key" ...]
        [--rate-min R] [--rate-max R] [--gamma0-c G] [--window N] [--require-steady]
        [--cox-merz-rate max|omega] [--out DIR] [--no-figures] [--json]
    rheodem experiment overlay EXP_TABLE SWEEP_TABLE [--vertical ss|fit|A]
        [--horizontal sr_crit|fit|B] [--sr-crit S] [--rate-crit R] [--exp-eta-r E]
        [--sr-column sr_attr|sr_repl] [--sim-sr-min S] [--sim-sr-max S]
        [--out DIR] [--no-figures] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

__all__ = ["register", "cmd_fit", "cmd_overlay"]


def _shift_arg(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


def _column_map(args: argparse.Namespace) -> Any:
    from rheodem.experiment.readers import InstrumentFormat, load_format

    base = load_format(args.column_map) if args.column_map else None
    if not args.map:
        return base
    extra: dict[str, str] = {}
    for item in args.map:
        if "=" not in item:
            raise ValueError(f"--map expects 'Source name=canonical_key', got {item!r}")
        src, key = item.rsplit("=", 1)
        extra[src.strip()] = key.strip()
    if base is None:
        return InstrumentFormat("custom", extra)
    return InstrumentFormat(base.name + "+map", {**extra, **base.columns}, base.delimiter, base.decimal,
                            base.units_row)


def _fail(cmd: str, exc: BaseException) -> int:
    print(f"rheodem experiment {cmd}: error: {exc}", file=sys.stderr)
    return 1


def cmd_fit(args: argparse.Namespace) -> int:
    """Run :func:`rheodem.experiment.workflow.run_fit` from parsed arguments."""
    from rheodem.experiment.readers import ExperimentFileError
    from rheodem.experiment.units import UnknownUnitError
    from rheodem.experiment.workflow import parse_viscosity, run_fit

    try:
        mu = parse_viscosity(args.solvent_viscosity)
        g0c = str(args.gamma0_c).strip()
        if g0c == "auto":
            gamma0_c = None
        elif g0c.endswith("%"):
            gamma0_c = float(g0c[:-1]) / 100.0
        else:
            gamma0_c = float(g0c)
        summary = run_fit(args.files, mu, out=args.out, flow_curve=args.flow_curve, fmt=_column_map(args),
                          rate_min=args.rate_min, rate_max=args.rate_max, gamma0_c=gamma0_c,
                          window=args.window, require_steady=args.require_steady,
                          cox_merz_rate=args.cox_merz_rate, figures=not args.no_figures)
    except (ExperimentFileError, UnknownUnitError, ValueError, OSError) as exc:
        return _fail("fit", exc)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        ci = summary["slope_ci95"]
        print(f"{summary['n_tests']} tests, {summary['n_fit']} in the master-curve fit "
              f"(gamma0_c = {summary['gamma0_c']:.3g}{' estimated' if summary['gamma0_c_estimated'] else ''})")
        print(f"slope = {summary['slope']:.4f} +/- {summary['slope_err']:.4f} "
              f"(95% CI {ci[0]:.4f} .. {ci[1]:.4f}), prefactor = {summary['prefactor']:.4g}")
        if summary["flow_curve"]:
            fc = summary["flow_curve"]
            print(f"flow curve: eta_R = {fc['eta_r_mean']:.4g} +/- {fc['eta_r_err']:.2g}, "
                  f"slope {fc['slope']:.3f} +/- {fc['slope_err']:.3f} ({'flat' if fc['flat'] else 'not flat'})")
        print(f"results in {summary['files']['summary']}")
    return 0


def cmd_overlay(args: argparse.Namespace) -> int:
    """Run :func:`rheodem.experiment.workflow.run_overlay` from parsed arguments."""
    from rheodem.experiment.readers import ExperimentFileError
    from rheodem.experiment.workflow import run_overlay

    try:
        summary = run_overlay(args.exp_table, args.sweep_table, out=args.out,
                              vertical=None if args.vertical is None else _shift_arg(args.vertical),
                              horizontal=_shift_arg(args.horizontal), sr_crit=args.sr_crit,
                              rate_crit=args.rate_crit, exp_eta_r=args.exp_eta_r, sr_column=args.sr_column,
                              sim_sr_min=args.sim_sr_min, sim_sr_max=args.sim_sr_max,
                              figures=not args.no_figures)
    except (ExperimentFileError, ValueError, OSError) as exc:
        return _fail("overlay", exc)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        e, s = summary["experiment_fit"], summary["simulation_fit"]
        print(f"vertical shift {summary['vertical_shift']:.4g} ({summary['vertical_method']}), "
              f"horizontal shift {summary['horizontal_shift']:.4g} s ({summary['horizontal_method']})")
        print(f"experiment slope {e['slope']:.4f} +/- {e['slope_err']:.4f}; "
              f"simulation slope {s['slope']:.4f} +/- {s['slope_err']:.4f}")
        print(f"results in {summary['files']['summary']}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``experiment`` command (with ``fit`` and ``overlay``) to ``subparsers``."""
    p = subparsers.add_parser("experiment", help="analyse rheometer data (time sweeps, flow curves)",
                              description="Rheometer data: master curve of time-sweep plateaus and overlay "
                                          "on simulations.")
    sub = p.add_subparsers(dest="experiment_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])

    f = sub.add_parser("fit", help="plateaus, regimes, master-curve power law, Cox-Merz",
                       description="Analyse time-sweep files (one test per file; canonical header "
                                   "'time [s],angular_frequency [rad/s],strain_amplitude [%],"
                                   "storage_modulus [Pa],loss_modulus [Pa]').")
    f.add_argument("files", nargs="+", metavar="FILES", help="time-sweep files")
    f.add_argument("--solvent-viscosity", required=True, metavar="X",
                   help="solvent viscosity, in Pa·s or with a unit ('2.5', '2500 mPa·s')")
    f.add_argument("--flow-curve", metavar="FILE", help="steady flow curve (shear_rate, viscosity, N1)")
    f.add_argument("--column-map", metavar="NAME|FILE",
                   help="column map: preset (canonical, trios, anton-paar) or JSON file")
    f.add_argument("--map", action="append", metavar="'Source=key'",
                   help="extra column mapping, repeatable (e.g. 'Osc. strain=strain_amplitude')")
    f.add_argument("--rate-min", type=float, metavar="R", help="fit range: smallest ω γ0 [1/s]")
    f.add_argument("--rate-max", type=float, metavar="R", help="fit range: largest ω γ0 [1/s]")
    f.add_argument("--gamma0-c", default="auto", metavar="G",
                   help="critical strain amplitude: a fraction (1 = 100 %%), a percentage ('100%%'), "
                        "or 'auto' (default: estimated from the ω dependence at each γ0)")
    f.add_argument("--window", type=int, metavar="N", help="plateau: last N points (default: after the transient)")
    f.add_argument("--require-steady", action="store_true", help="leave drifting plateaus out of the fit")
    f.add_argument("--cox-merz-rate", choices=("max", "omega"), default="max",
                   help="match γ̇ to ω γ0 (max, default) or to ω (classical Cox-Merz)")
    f.add_argument("--out", default="experiment_out", metavar="DIR", help="output directory")
    f.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    f.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    f.set_defaults(func=cmd_fit)

    o = sub.add_parser("overlay", help="shift the experiment onto simulated η*_R(Sr)",
                       description="Overlay an experimental plateau table (plateaus.csv or fit.json of "
                                   "'experiment fit') on a simulation sweep table.")
    o.add_argument("exp_table", metavar="EXP_TABLE", help="plateaus.csv or fit.json")
    o.add_argument("sweep_table", metavar="SWEEP_TABLE",
                   help="CSV with flow, eta_r, eta_star, sr_attr and/or sr_repl per simulated case")
    o.add_argument("--vertical", metavar="ss|fit|A",
                   help="vertical shift: match SS η_R (ss), least squares (fit) or a factor "
                        "(default: ss if the experimental η_R is known, else fit)")
    o.add_argument("--horizontal", default="sr_crit", metavar="sr_crit|fit|B",
                   help="horizontal shift: map γ̇_crit to Sr_crit (default), least squares (fit) "
                        "or a factor [s]")
    o.add_argument("--sr-crit", type=float, default=1.0, metavar="S", help="Sr_crit (default 1)")
    o.add_argument("--rate-crit", type=float, metavar="R",
                   help="experimental γ̇_crit [1/s] (default: where the fit reaches the SS level)")
    o.add_argument("--exp-eta-r", type=float, metavar="E", help="experimental SS relative viscosity")
    o.add_argument("--sr-column", choices=("sr_attr", "sr_repl"), help="Sr column of the sweep table")
    o.add_argument("--sim-sr-min", type=float, metavar="S", help="simulated OS fit range: smallest Sr")
    o.add_argument("--sim-sr-max", type=float, metavar="S", help="simulated OS fit range: largest Sr (default: Sr_crit)")
    o.add_argument("--out", default="experiment_out", metavar="DIR", help="output directory")
    o.add_argument("--no-figures", action="store_true", help="skip overlay.png")
    o.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    o.set_defaults(func=cmd_overlay)
    return p
