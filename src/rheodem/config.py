"""Run configuration: TOML file -> validated, fully resolved configuration.

Every key is declared once in :data:`SCHEMA` with its type, default, allowed range,
unit and meaning; :func:`load_config` (file) and :func:`resolve_config` (dict) fill in
defaults, reject unknown keys and out-of-range values with a message naming the key
and the allowed range, and check the cross-key rules, all before any work starts.

Units are code units: length = small-particle radius a, viscosity mu_f = 1, time in
the unit of the shear rate / frequency given.

(Over 500 lines, one concern: the declaration of every key and its validation; the typed view and
the JSON Schema made from it are in :mod:`rheodem.sections`.)
"""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range."""


@dataclass(frozen=True)
class Field:
    """One configuration key.

    Args:
        kind: ``"int"``, ``"float"``, ``"str"`` or ``"bool"``.
        default: value when absent; ``REQUIRED`` when it must be given; ``None`` for optional.
        lo, hi: allowed range; ``lo_open``/``hi_open`` make the bound exclusive.
        choices: allowed strings.
        doc: meaning and unit.
    """

    kind: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None

    def describe_range(self) -> str:
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        if self.lo is None and self.hi is None:
            return f"a {self.kind}"
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"a {self.kind} in {left}{lo}, {hi}{right}"


REQUIRED = object()

#: Sections that are switched on by being present in the file.
OPTIONAL_SECTIONS = ("repulsion", "attraction")

SCHEMA: dict[str, dict[str, Field]] = {
    "system": {
        "n_particles": Field("int", 500, "number of spheres", 2, 10_000_000),
        "volume_fraction": Field("float", 0.40, "solid volume fraction phi (random packing: below 0.64)",
                                 0.0, 0.64, lo_open=True, hi_open=True),
        "size_ratio": Field("float", 1.0, "large/small radius ratio (1 = monodisperse)", 1.0, 10.0),
        "large_volume_share": Field("float", 0.5, "share of the solid volume in large spheres", 0.0, 1.0),
        "seed": Field("int", 1, "random seed of the initial packing", 0, 2**63 - 1),
        "configuration": Field("str", None, "optional initial configuration file (LF_DEM/HLGD text format); "
                                            "N, phi, radii and box then come from the file"),
        "configuration_axes": Field("str", None, "axis convention of the configuration file: \"hlgd\" (flow y, "
                                                 "gradient z: the authors' seed files), \"lfdem\" (flow x, "
                                                 "gradient z), "
                                                 "\"rheodem\" (flow x, gradient y) or a permutation such as \"yzx\" "
                                                 "(new x = file y, ...); not given: \"hlgd\", and run.json and "
                                                 "`rheodem info` say so",
                                    choices=("hlgd", "lfdem", "rheodem", "xyz", "xzy", "yxz", "yzx", "zxy", "zyx")),
    },
    "flow": {
        "type": Field("str", "steady", "flow protocol: \"steady\" (imposed rate), \"oscillatory\", \"stress\" "
                                       "(imposed shear stress, overdamped), \"reversal\" (forward shear to "
                                       "pre_strain, then reversed) or \"sequence\" (the [flow] segments table)",
                      choices=("steady", "oscillatory", "stress", "reversal", "sequence")),
        "shear_rate": Field("float", 0.01, "steady shear rate gamma_dot [1/time] (steady; reversal: the forward "
                                           "rate)", 0.0, None, lo_open=True),
        "strain": Field("float", 10.0, "total strain of a steady or stress run (accumulated |strain|); reversal: "
                                       "the strain after the reversal", 0.0, None, lo_open=True),
        "shear_stress": Field("float", None, "imposed shear stress sigma_xy (stress; reversal: the forward stress) "
                                             "in [flow] stress_units", 0.0, None, lo_open=True),
        "stress_units": Field("str", "viscous", "unit of shear_stress (and of the segments' shear_stress): "
                                                "\"viscous\" = mu_f x (1/time), the code unit, so that the rate "
                                                "comes out in 1/time; \"repulsion\" = F_r/a^2 (LF_DEM's -s Xr; "
                                                "needs [repulsion] force); \"critical_load\" = F_CL/a^2 (LF_DEM's "
                                                "-s Xcl; needs [contact] critical_load > 0)",
                              choices=("viscous", "repulsion", "critical_load")),
        "pre_strain": Field("float", None, "reversal: strain gamma_pre of the forward shear before the reversal",
                            0.0, None, lo_open=True),
        "segments": Field("segments", None, "sequence: list of tables, one per segment, each with one of "
                                            "shear_rate [1/time] / shear_stress [stress_units] and one of strain "
                                            "(accumulated |strain| > 0) / duration [time] > 0; optional samples "
                                            "(stress rows over the segment) and label"),
        "strain_amplitude": Field("float", REQUIRED, "oscillation strain amplitude gamma0 (oscillatory)",
                                  0.0, 100.0, lo_open=True),
        "angular_frequency": Field("float", REQUIRED, "oscillation angular frequency omega [rad/time]",
                                   0.0, None, lo_open=True),
        "cycles": Field("float", 20.0, "number of oscillation cycles", 0.0, 1e9, lo_open=True),
        "zero_velocity_plane": Field("str", "center", "height where the undisturbed flow vanishes "
                                                      "(\"center\" as the authors, or \"bottom\")",
                                     choices=("center", "bottom")),
        "until_steady": Field("bool", False, "stop when the plateau drift test of `rheodem analyze` passes "
                                             "over the trailing [analysis] window (needs max_cycles / max_strain)"),
        "max_cycles": Field("float", None, "oscillatory with until_steady: most cycles to run", 0.0, 1e9,
                            lo_open=True),
        "max_strain": Field("float", None, "steady with until_steady: largest strain to run", 0.0, None,
                            lo_open=True),
        "absorbing_stop": Field("bool", True, "oscillatory (overdamped): stop when a whole cycle had no pair inside "
                                              "any interaction range and no contact at any step and affine motion "
                                              "brings none into range (then every later cycle is the same: "
                                              "stop.reason \"absorbing\")"),
    },
    "lubrication": {
        "inner_cutoff": Field("float", 0.001, "inner gap cutoff h_in [a_min]", 0.0, 0.1, lo_open=True),
        "outer_cutoff": Field("float", 0.2, "outer gap cutoff h_out [a_min]", 0.0, 2.0, lo_open=True),
    },
    "contact": {
        "kn": Field("float", 1.0e4, "normal spring constant k_n [force/length]", 0.0, None, lo_open=True),
        "kt": Field("float", None, "tangential spring constant k_t [force/length] (default 2/7 k_n)", 0.0, None),
        "friction": Field("float", 0.5, "Coulomb friction coefficient mu_c", 0.0, 10.0),
        "critical_load": Field("float", 0.0, "critical load F_CL [force] (0: always frictional)", 0.0, None),
        "normal_damping": Field("float", 0.0, "normal dashpot gamma_n [force time/length]", 0.0, None),
    },
    "repulsion": {
        "force": Field("float", None, "repulsive force scale F_r [force]", 0.0, None, lo_open=True),
        "sr": Field("float", None, "relative shear rate Sr_repl = b gamma_dot_ref / F_r (sets F_r)",
                    0.0, None, lo_open=True),
        "debye_length": Field("float", 0.05, "Debye length 1/kappa [a]", 0.0, 10.0, lo_open=True),
        "cutoff": Field("float", 0.2, "largest gap with repulsion [a]", 0.0, 2.0, lo_open=True),
    },
    "attraction": {
        "hamaker": Field("float", REQUIRED, "Hamaker constant A [force length]", 0.0, None, lo_open=True),
        "epsilon": Field("float", 0.1, "regularisation eps / abar", 0.0, 10.0, lo_open=True),
        "cutoff": Field("float", 0.2, "largest gap with attraction [a]", 0.0, 2.0, lo_open=True),
    },
    "integrator": {
        "type": Field("str", "overdamped", "time integrator: \"inertial\" (modified velocity-Verlet) or "
                                         "\"overdamped\" (St -> 0, one sparse solve per step)",
                      choices=("inertial", "overdamped")),
        "dt": Field("float", 2.0e-4, "time step [time] (inertial: bounded by the lubrication relaxation time; "
                                     "overdamped: used only with adaptive = false)",
                    0.0, 1.0, lo_open=True),
        "density": Field("float", 1.0, "particle density rho [mu_f time / a^2] (inertial)", 0.0, None, lo_open=True),
        "adaptive": Field("bool", True, "overdamped: adapt the step to the motion (false: fixed dt)"),
        "scheme": Field("str", "auto", "overdamped position update: \"heun_events\" (Heun with the pair "
                                       "interactions held over each step, the cutoff crossings inside the step "
                                       "located and corrected, and local error control), \"heun\" (predictor-"
                                       "corrector with displacement-bounded steps, two solves, second order), "
                                       "\"euler\" (one solve, first order) or \"auto\" (heun_events in oscillatory "
                                       "and steady shear and under imposed stress, euler in rate-controlled "
                                       "reversal and sequence flows); under imposed stress heun_events or euler "
                                       "(the rate solved at every stage)",
                        choices=("auto", "heun_events", "heun", "euler")),
        "error_tolerance": Field("float", 1.0e-4, "heun_events: largest local error of a step, on the "
                                                  "non-affine displacement [a_min]", 0.0, 1.0, lo_open=True),
        "gap_tolerance": Field("float", 1.0e-2, "heun_events: largest local error of a lubricated gap, relative "
                                                "to max(h, h_in)", 0.0, 1.0, lo_open=True),
        "max_displacement": Field("float", 1.0e-3, "overdamped: largest non-affine or sliding displacement "
                                                   "per step [a_min]", 0.0, 1.0, lo_open=True),
        "gap_fraction": Field("float", 0.2, "overdamped: largest fraction of a closing gap (at least h_in) "
                                            "crossed in one step", 0.0, 1.0, lo_open=True),
        "max_strain_step": Field("float", None, "overdamped: largest strain increment per step (default "
                                                "5e-3; heun_events 2.5e-3, which bounds the error of the "
                                                "crossing corrections)", 0.0, 1.0, lo_open=True),
        "cg_tolerance": Field("float", None, "overdamped: relative residual |b - R U| / |b| of the conjugate-gradient "
                                             "solves (default 1e-6 for heun / euler, which changes stresses by ~4e-7 "
                                             "relative to 1e-10; 1e-4 for heun_events, whose warm starts and error "
                                             "control make the step error, not the solve, the limit)",
                              0.0, 1e-2, lo_open=True),
        "cg_max_iterations": Field("int", 5000, "overdamped: iteration cap of the solve", 10, 10_000_000),
        "initial_velocities": Field("str", "affine", "inertial start: \"affine\" (u = U_inf, w = 0, as the "
                                                       "authors) or \"force_balanced\" (the overdamped solution at "
                                                       "t = 0, no start-up transient)",
                                    choices=("affine", "force_balanced")),
        "offset_lag": Field("bool", False, "evaluate forces with the previous step's Lees–Edwards offset, "
                                           "a quirk of the authors' code kept for bit-level comparison "
                                           "(MODEL.md: false)"),

        "threads": Field("int", None, "Numba threads of the run's kernels (default: NUMBA_NUM_THREADS, which "
                                      "sweeps set to 1 per worker); at most numba.config.NUMBA_NUM_THREADS. "
                                      "Results are bit-identical for any count", 1, 65536),
    },
    "neighbors": {
        "skin": Field("float", 0.3, "Verlet skin [a]", 0.0, 5.0, lo_open=True),
    },
    "output": {
        "stress_samples_per_unit_strain": Field("int", 100, "stress rows per unit strain (steady)", 1, 10_000_000),
        "stress_samples_per_cycle": Field("int", 100, "stress rows per cycle (oscillatory)", 4, 10_000_000),
        "frames_per_unit_strain": Field("float", 1.0, "trajectory frames per unit strain (steady; 0 = none)",
                                        0.0, 1e6),
        "frames_per_cycle": Field("int", 0, "trajectory frames per cycle besides the one at each cycle "
                                            "start (oscillatory)", 0, 100_000),
        "checkpoint_interval": Field("float", 60.0, "wall-clock seconds between checkpoints", 0.0, None,
                                     lo_open=True),
        "sample_times": Field("str", "auto", "how stress rows are timed: \"exact\" (a step lands on every "
                                              "sample time), \"interpolated\" (steps land only on cycle starts "
                                              "or units of strain, frames and the end; the rows between two "
                                              "solves are interpolated, flagged in the column interpolated, and "
                                              "carry the exact integrals of Sxy cos/sin over every step: "
                                              "heun_events in steady or oscillatory shear), \"auto\" "
                                              "(interpolated in oscillatory shear where it runs, else exact)",
                              choices=("auto", "exact", "interpolated")),
    },
    "analysis": {
        "window": Field("int", 10, "trailing cycles (oscillatory) or units of strain (steady) of the plateau "
                                   "and its drift test (rheodem analyze, until_steady; below 5 the test means "
                                   "little)", 5, 1_000_000),
        "activity_threshold": Field("float", 0.01, "stroboscopic displacement [a_min] above which a particle counts "
                                                   "as active (activity.csv, oscillatory runs)", 0.0, 10.0,
                                    lo_open=True),
    },
    "groups": {
        "sr_prefactor": Field("float", 1.0e-3, "c in b = 6 pi mu a^2 c of the relative shear rates",
                              0.0, None, lo_open=True),
    },
}


def _check_value(section: str, key: str, field: Field, value: Any) -> Any:
    where = f"[{section}] {key}"
    if field.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
    elif field.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
    elif field.kind == "segments":  # checked in detail by _resolve_segments
        if not isinstance(value, list):
            raise ConfigError(f"{where}: must be a list of tables (segments = [{{shear_rate = 0.01, strain = 5}}, "
                              f"...] or [[flow.segments]] tables), got {value!r}")
        return value
    elif field.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    elif field.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
        if field.choices and value not in field.choices:
            raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
        return value
    if field.lo is not None and (value < field.lo or (field.lo_open and value == field.lo)):
        raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
    if field.hi is not None and (value > field.hi or (field.hi_open and value == field.hi)):
        raise ConfigError(f"{where}: must be {field.describe_range()}, got {value!r}")
    return value


def _unknown(kind: str, name: str, allowed: list[str]) -> ConfigError:
    lowered = {a.lower(): a for a in allowed}
    hint = [lowered[h] for h in difflib.get_close_matches(name.lower(), list(lowered), n=1)]
    extra = f" (did you mean '{hint[0]}'?)" if hint else ""
    return ConfigError(f"unknown {kind} '{name}'{extra}; allowed: {', '.join(allowed)}")


def resolve_config(raw: dict[str, Any], base_dir: Path | None = None) -> dict[str, Any]:
    """Validate a raw nested dict and return the fully resolved configuration.

    Optional sections (``repulsion``, ``attraction``) stay absent when not given;
    every other section is filled with its defaults.
    """
    if not isinstance(raw, dict):
        raise ConfigError("configuration must be a table of sections")
    out: dict[str, Any] = {}
    for section in raw:
        if section not in SCHEMA:
            raise _unknown("section", section, list(SCHEMA))
        if not isinstance(raw[section], dict):
            raise ConfigError(f"[{section}] must be a table, got {raw[section]!r}")
    flow_type = raw.get("flow", {}).get("type", SCHEMA["flow"]["type"].default)
    for section, fields in SCHEMA.items():
        if section in OPTIONAL_SECTIONS and section not in raw:
            continue
        given = raw.get(section, {})
        for key in given:
            if key not in fields:
                raise _unknown(f"key in [{section}]", key, list(fields))
        resolved: dict[str, Any] = {}
        for key, field in fields.items():
            if key in given:
                resolved[key] = _check_value(section, key, field, given[key])
            elif field.default is REQUIRED:
                needed = section != "flow" or flow_type == "oscillatory"
                if needed:
                    why = ' for type = "oscillatory"' if section == "flow" else ""
                    raise ConfigError(f"[{section}] {key}: required{why} ({field.doc}; "
                                      f"{field.describe_range()})")
                resolved[key] = None
            else:
                resolved[key] = field.default
        out[section] = resolved
    _cross_checks(out, raw, base_dir)
    return out


def _cross_checks(cfg: dict[str, Any], raw: dict[str, Any], base_dir: Path | None) -> None:
    sysc = cfg["system"]
    if sysc["configuration"] is not None:
        path = Path(sysc["configuration"])
        if not path.is_absolute() and base_dir is not None:
            path = (base_dir / path).resolve()
        if not path.is_file():
            raise ConfigError(f"[system] configuration: file not found: {path}")
        sysc["configuration"] = str(path)
        for key in ("n_particles", "volume_fraction", "size_ratio", "large_volume_share"):
            if key in raw.get("system", {}):
                raise ConfigError(f"[system] {key}: not allowed together with 'configuration' "
                                  "(N, phi, radii and box come from the file)")
    elif sysc["volume_fraction"] > 0.60:
        raise ConfigError("[system] volume_fraction: random packings are generated up to 0.60 "
                          f"(allowed range (0, 0.60] without a configuration file), got {sysc['volume_fraction']}")
    lub = cfg["lubrication"]
    if lub["inner_cutoff"] >= lub["outer_cutoff"]:
        raise ConfigError(f"[lubrication] inner_cutoff ({lub['inner_cutoff']}) must be smaller than "
                          f"outer_cutoff ({lub['outer_cutoff']})")
    given_int = raw.get("integrator", {})
    if "type" not in given_int and ("density" in given_int or ("dt" in given_int and "adaptive" not in given_int)):
        # dt and density are the inertial scheme's parameters (the overdamped step adapts):
        # a file that sets them without a type is an inertial configuration
        cfg["integrator"]["type"] = "inertial"
    con = cfg["contact"]
    if con["kt"] is None:
        con["kt"] = con["kn"] * 2.0 / 7.0
    flow = cfg["flow"]
    given_flow = raw.get("flow", {})
    kind = flow["type"]
    if kind != "oscillatory":
        for key in ("strain_amplitude", "angular_frequency", "cycles", "max_cycles"):
            if key in given_flow:
                raise ConfigError(f'[flow] {key}: only for type = "oscillatory" (this flow is "{kind}")')
        flow["strain_amplitude"] = flow["angular_frequency"] = flow["cycles"] = None
        length, cap = "strain", "max_strain"
    else:
        for key in ("shear_rate", "strain", "max_strain"):
            if key in given_flow:
                raise ConfigError(f'[flow] {key}: only for type = "steady" (this flow is "oscillatory"; '
                                  "give strain_amplitude, angular_frequency, cycles)")
        flow["shear_rate"] = flow["strain"] = None
        length, cap = "cycles", "max_cycles"
    _check_protocol(cfg, given_flow)
    if kind in PROTOCOL_FLOWS and cfg["integrator"]["type"] != "overdamped":
        raise ConfigError(f'[integrator] type: "{cfg["integrator"]["type"]}" follows steady and oscillatory shear '
                          f'only; a "{kind}" flow needs type = "overdamped"')
    _check_until_steady(cfg, given_flow, length, cap)
    _resolve_scheme(cfg)
    if "repulsion" in cfg:
        rep = cfg["repulsion"]
        if (rep["force"] is None) == (rep["sr"] is None):
            raise ConfigError("[repulsion]: give exactly one of 'force' (F_r > 0) or 'sr' (Sr_repl > 0)")


#: Flow types built from segments (the overdamped integrator; heun_events or Euler steps for stress control).
PROTOCOL_FLOWS = ("stress", "reversal", "sequence")
#: Keys of one [flow] segments entry.
SEGMENT_KEYS = ("shear_rate", "shear_stress", "strain", "duration", "samples", "label")


def _check_protocol(cfg: dict[str, Any], given_flow: dict[str, Any]) -> None:
    """The keys of the stress, reversal and sequence flows (before any work, naming the key)."""
    flow = cfg["flow"]
    kind = flow["type"]
    if kind in ("steady", "oscillatory"):
        for key in ("shear_stress", "pre_strain", "segments", "stress_units"):
            if key in given_flow:
                raise ConfigError(f'[flow] {key}: only for type = "stress", "reversal" or "sequence" '
                                  f'(this flow is "{kind}")')
        return
    if kind == "stress":
        for key in ("shear_rate", "pre_strain", "segments"):
            if key in given_flow:
                why = ("the rate is an output of a stress-controlled run; give shear_stress" if key == "shear_rate"
                       else 'not used with type = "stress"')
                raise ConfigError(f"[flow] {key}: {why}")
        if flow["shear_stress"] is None:
            raise ConfigError('[flow] shear_stress: required for type = "stress" (the imposed shear stress in '
                              f"[flow] stress_units; {SCHEMA['flow']['shear_stress'].describe_range()})")
        flow["shear_rate"] = None
    elif kind == "reversal":
        if "segments" in given_flow:
            raise ConfigError('[flow] segments: not used with type = "reversal" (use type = "sequence")')
        if flow["pre_strain"] is None:
            raise ConfigError('[flow] pre_strain: required for type = "reversal" (the strain gamma_pre of the '
                              "forward shear before the reversal; a float in (0, inf))")
        if "shear_rate" in given_flow and "shear_stress" in given_flow:
            raise ConfigError('[flow] shear_stress: give either shear_rate (rate-controlled reversal) or '
                              "shear_stress (stress-controlled reversal), not both")
        if flow["shear_stress"] is not None:
            flow["shear_rate"] = None
    else:  # sequence
        for key in ("shear_rate", "shear_stress", "strain", "pre_strain"):
            if key in given_flow:
                raise ConfigError(f'[flow] {key}: not used with type = "sequence" (each entry of [flow] '
                                  "segments gives its own rate or stress and length)")
        flow["shear_rate"] = flow["strain"] = None
        flow["segments"] = _resolve_segments(flow["segments"])
    if flow["shear_stress"] is None and "stress_units" in given_flow and not (
            kind == "sequence" and any(s["shear_stress"] is not None for s in flow["segments"])):
        raise ConfigError("[flow] stress_units: only with an imposed shear stress")
    units = flow["stress_units"]
    has_stress = flow["shear_stress"] is not None or (
        kind == "sequence" and any(s["shear_stress"] is not None for s in flow["segments"]))
    if has_stress and units == "repulsion":
        rep = cfg.get("repulsion")
        if rep is None or rep["force"] is None:
            raise ConfigError('[repulsion] force: required with [flow] stress_units = "repulsion" (the stress is '
                              "given in units of F_r/a^2; [repulsion] sr would set F_r from the rate, which a "
                              "stress-controlled run does not impose)")
    if has_stress and units == "critical_load" and not cfg["contact"]["critical_load"] > 0:
        raise ConfigError('[contact] critical_load: must be > 0 with [flow] stress_units = "critical_load" (the '
                          "stress is given in units of F_CL/a^2)")
    if cfg.get("repulsion") is not None and cfg["repulsion"]["sr"] is not None and has_stress and units != "viscous":
        raise ConfigError("[repulsion] sr: not with a stress in force units; give [repulsion] force")


def _resolve_segments(segments: list[Any]) -> list[dict[str, Any]]:
    """Validate the [flow] segments table of a sequence; every entry gets every key."""
    if not segments:
        raise ConfigError('[flow] segments: required for type = "sequence" (a list of tables: shear_rate or '
                          "shear_stress, and strain or duration)")
    out = []
    for k, seg in enumerate(segments):
        where = f"[flow] segments[{k}]"
        if not isinstance(seg, dict):
            raise ConfigError(f"{where}: must be a table (e.g. {{shear_rate = 0.01, strain = 5}}), got {seg!r}")
        for key in seg:
            if key not in SEGMENT_KEYS:
                raise _unknown(f"key in {where}", key, list(SEGMENT_KEYS))
        if ("shear_rate" in seg) == ("shear_stress" in seg):
            raise ConfigError(f"{where}: give exactly one of shear_rate [1/time] or shear_stress [stress_units]")
        if ("strain" in seg) == ("duration" in seg):
            raise ConfigError(f"{where}: give exactly one of strain (accumulated |strain|) or duration [time]")
        r = {key: None for key in SEGMENT_KEYS}
        for key in ("shear_rate", "shear_stress", "strain", "duration"):
            if key in seg:
                v = seg[key]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{where}.{key}: must be a finite number, got {v!r}")
                r[key] = float(v)
        for key in ("strain", "duration"):
            if r[key] is not None and not r[key] > 0:
                raise ConfigError(f"{where}.{key}: must be > 0 (a zero-length segment), got {r[key]!r}")
        if r["strain"] is not None and (r["shear_rate"] == 0.0 or r["shear_stress"] == 0.0):
            what = "shear_rate" if r["shear_rate"] is not None else "shear_stress"
            raise ConfigError(f"{where}.{what}: a segment of given strain needs a nonzero rate or stress "
                              "(give a duration for rest or recovery)")
        if "samples" in seg:
            v = seg["samples"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.samples: must be an int >= 1 (stress rows over the segment), got {v!r}")
            r["samples"] = int(v)
        if "label" in seg:
            if not isinstance(seg["label"], str):
                raise ConfigError(f"{where}.label: must be a string, got {seg['label']!r}")
            r["label"] = seg["label"]
        out.append(r)
    return out


def _check_until_steady(cfg: dict[str, Any], given_flow: dict[str, Any], length: str, cap: str) -> None:
    """until_steady needs a cap (max_cycles / max_strain) at least as long as the analysis window;
    then the cap is the run length and the fixed length key is not used."""
    flow = cfg["flow"]
    window = cfg["analysis"]["window"]
    unit = "cycles" if length == "cycles" else "units of strain"
    if flow["until_steady"] and flow["type"] in ("reversal", "sequence"):
        raise ConfigError(f'[flow] until_steady: only for steady, oscillatory and stress flows (a "{flow["type"]}" '
                          "runs its segments to their ends)")
    if not flow["until_steady"]:
        if cap in given_flow:
            raise ConfigError(f"[flow] {cap}: only with until_steady = true (the run length is [flow] {length})")
        return
    if flow[cap] is None:
        raise ConfigError(f"[flow] {cap}: required with until_steady = true (the longest run, in {unit}; "
                          f"a float in (0, inf])")
    if length in given_flow:
        raise ConfigError(f"[flow] {length}: not used with until_steady = true (the run ends when steady or "
                          f"at [flow] {cap})")
    if flow[cap] < window:
        raise ConfigError(f"[flow] {cap}: must be at least the analysis window ([analysis] window = {window} "
                          f"{unit}), got {flow[cap]:g}")
    flow[length] = flow[cap]


#: Per-scheme defaults of [integrator] max_strain_step and cg_tolerance.
DEFAULT_MAX_STRAIN_STEP = {"heun_events": 2.5e-3, "heun": 5.0e-3, "euler": 5.0e-3}
DEFAULT_CG_TOLERANCE = {"heun_events": 1.0e-4, "heun": 1.0e-6, "euler": 1.0e-6}


def _check_threads(threads: int | None) -> None:
    """``[integrator] threads`` within what Numba was started with (checked before any work)."""
    if threads is None:
        return
    import numba
    most = int(numba.config.NUMBA_NUM_THREADS)
    if threads > most:
        raise ConfigError(f"[integrator] threads: must be at least 1 and at most {most} (numba.config."
                          f"NUMBA_NUM_THREADS; set the environment variable NUMBA_NUM_THREADS before starting "
                          f"Python to allow more), got {threads}")


def _imposes_stress(flow: dict[str, Any]) -> bool:
    """A stress, reversal or sequence flow with an imposed shear stress (in some segment)."""
    if flow["type"] not in PROTOCOL_FLOWS:
        return False
    return flow["shear_stress"] is not None or (
        flow["type"] == "sequence" and any(s["shear_stress"] is not None for s in flow["segments"]))


#: Flows whose ``scheme = "auto"`` is ``"heun_events"`` (overdamped; validated against tight
#: references: oscillatory by benchmarks/bench_cycle.py, steady by benchmarks/bench_ss_scheme.py;
#: imposed stress, in any flow, by benchmarks/bench_stress_scheme.py). Rate-controlled reversal
#: and sequence flows run ``"euler"``.
AUTO_HEUN_EVENTS_FLOWS = ("oscillatory", "steady")


def dense_output_supported(integrator_type: str, scheme: str, adaptive: bool, kind: str) -> bool:
    """Whether ``[output] sample_times = "interpolated"`` can run: the overdamped
    ``heun_events`` scheme with adaptive steps in a rate-controlled flow of one segment
    (``kind`` steady or oscillatory; not imposed stress, reversal or sequence)."""
    return (integrator_type == "overdamped" and scheme == "heun_events" and adaptive
            and kind in ("steady", "oscillatory"))


def auto_scheme(kind: str, integrator_type: str = "overdamped", imposes_stress: bool = False) -> str:
    """What ``[integrator] scheme = "auto"`` resolves to: ``"heun_events"`` in oscillatory shear,
    in overdamped steady shear and under an imposed stress (``imposes_stress``: a stress flow,
    or a reversal or sequence with a stress segment), ``"euler"`` otherwise. An inertial steady
    run keeps ``"euler"`` recorded, as before (the inertial integrator reads no scheme)."""
    if kind == "oscillatory" or (integrator_type == "overdamped" and (kind in AUTO_HEUN_EVENTS_FLOWS or imposes_stress)):
        return "heun_events"
    return "euler"


def _resolve_scheme(cfg: dict[str, Any]) -> None:
    """Resolve ``scheme = "auto"`` and the scheme's default strain step (recorded as used)."""
    integ = cfg["integrator"]
    kind = cfg["flow"]["type"]
    if integ["scheme"] == "auto":
        integ["scheme"] = auto_scheme(kind, integ["type"], _imposes_stress(cfg["flow"]))
    if kind in PROTOCOL_FLOWS and integ["type"] == "overdamped":
        stress = _imposes_stress(cfg["flow"])
        if stress and integ["scheme"] == "heun":
            raise ConfigError('[integrator] scheme: imposed stress is integrated with "heun_events" or Euler steps '
                              '(the rate is solved at each stage, LF_DEM\'s method), not "heun"; set scheme = '
                              '"heun_events", "euler" or "auto"')
        if stress and not integ["adaptive"]:
            raise ConfigError("[integrator] adaptive: imposed stress needs adaptive steps (the step lands on "
                              "strains; a fixed dt cannot)")
    _check_threads(integ.get("threads"))
    if cfg["output"]["sample_times"] == "interpolated" and not dense_output_supported(
            integ["type"], integ["scheme"], integ["adaptive"], kind):
        raise ConfigError('[output] sample_times: "interpolated" needs the overdamped "heun_events" scheme with '
                          'adaptive steps in steady or oscillatory shear (rate-controlled, one segment); use '
                          '"exact" or "auto"')
    if integ["max_strain_step"] is None:
        integ["max_strain_step"] = DEFAULT_MAX_STRAIN_STEP[integ["scheme"]]
    if integ["cg_tolerance"] is None:
        integ["cg_tolerance"] = DEFAULT_CG_TOLERANCE[integ["scheme"]]


def as_recorded(current: dict[str, Any], recorded: dict[str, Any]) -> dict[str, Any] | None:
    """``current`` (a resolved configuration) without the keys a run recorded with an older
    version's resolved configuration ``recorded`` lacks, when each such key holds its schema
    default (a key added since, whose default is what the older version did); None when a
    missing key holds another value or ``recorded`` has a section ``current`` lacks.

    A resume compares ``as_recorded(current, recorded)`` with ``recorded``: a run started
    before ``[integrator] threads`` existed resumes under a version that has it, as long as the
    new keys are left at their defaults. A key that ``recorded`` has and ``current`` lacks, or any
    value that differs, still makes the two configurations different.
    """
    if set(recorded) - set(current):
        return None
    out: dict[str, Any] = {}
    for section, table in current.items():
        old = recorded.get(section)
        if not isinstance(table, dict):
            if section not in recorded:
                return None
            out[section] = table
            continue
        if section not in recorded:
            old = {}  # a section added since: every key of it must be at its default
        elif not isinstance(old, dict):
            return None
        fields = SCHEMA.get(section, {})
        kept = {}
        for key, value in table.items():
            if key in old:
                kept[key] = value
                continue
            field = fields.get(key)
            if field is None or field.default is REQUIRED or field.default != value:
                return None
        if section in recorded:
            out[section] = kept
    return out


def read_toml(path: str | Path, what: str = "configuration file") -> dict[str, Any]:
    """Parse a TOML file; a missing file or bad TOML raises :class:`ConfigError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} not found: {path}")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and validate a TOML configuration file (relative paths resolve next to it)."""
    raw = read_toml(path)
    return resolve_config(raw, base_dir=Path(path).resolve().parent)


def with_overrides(cfg: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Copy of a raw config dict with dotted-key overrides (``{"flow.cycles": 5}``)."""
    out = copy.deepcopy(cfg)
    for dotted, value in overrides.items():
        section, _, key = dotted.partition(".")
        out.setdefault(section, {})[key] = value
    return out
