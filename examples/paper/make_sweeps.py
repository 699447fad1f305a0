"""Write the sweep files of the paper's study (quick_*.toml, full_*.toml) from one place.

    python examples/paper/make_sweeps.py        # rewrites the eight sweep files next to this script

Relative shear rates from 1e-4 to 1e1 in half decades (11 values), as the paper's Fig. 2
spans them with c = 1e-3 (so that Sr_crit ~ 1):

- repulsive: ``repulsion.sr`` = Sr_repl directly (F_r = b gamma0 omega / Sr_repl, b = 6 pi a^2 c);
- adhesive: repulsion + van der Waals attraction with the potential's shape kept (F_r = A,
  as in the quick study before), and the Hamaker constant set for a *target* Sr_attr:
  ``A = b gamma0 omega / (k_a Sr_attr)`` with ``k_a = F_a / A = abar / (12 <h>^2 + 12 eps^2)``
  evaluated at <h> = 0.07 a, abar = 1, eps = 0.1 abar (k_a = 5.59). Sr_attr is an output of
  the analysis (the median gap <h> of each run), so the figures use the *measured* values;
  the targets only place the runs.

The quick variant (~1.3 h on 2 free cores): gamma0 in {0.05, 0.1}, the paper's two configurations
(bidisperse radius ratio 1.4 and monodisperse, ../shared/configurations), omega = 0.1, OS
until steady with a cap of 200 cycles (adhesive OS on the bidisperse configuration only),
SS (gamma_dot = 0.01) over the forces of the gamma0 = 0.1 series for 6 units of strain. The full variant (a cluster through
``rheodem sweep --scheduler``): also gamma0 = 0.02 and 0.2, cap 10^4 cycles, SS for 20 units
of strain.
"""

from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
C = 1e-3
B = 6.0 * math.pi * C
OMEGA = 0.1
SR = [10.0 ** (k / 2.0) for k in range(-8, 3)]  # 1e-4 ... 1e1 in half decades
K_A = 1.0 / (12 * 0.07**2 + 12 * 0.1**2)
CONFIGS = ["../../../shared/configurations/D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat",
           "../../../shared/configurations/D3N500VF0.4MonoCubic_1_.dat"]


def fmt(x: float) -> str:
    return f"{x:.4g}"


def lst(xs) -> str:
    return "[" + ", ".join(fmt(x) if isinstance(x, float) else repr(x).replace("'", '"') for x in xs) + "]"


def hamaker(gamma0: float, sr: float, omega: float = OMEGA) -> float:
    return B * gamma0 * omega / (K_A * sr)


def write(name: str, text: str) -> None:
    (HERE / name).write_text(text)
    print("wrote", HERE / name)


def main() -> None:
    header = "# written by make_sweeps.py: edit that script, not this file\n"
    for variant, gammas, configs, cap in (("quick", [0.05, 0.1], CONFIGS, 200),
                                          ("full", [0.02, 0.05, 0.1, 0.2], CONFIGS, 10000)):
        n_os = len(gammas) * len(configs) * len(SR)
        extra_cfg = f'"system.configuration" = {lst(configs)}\n'
        write(f"{variant}_os_repulsive.toml", header + f'''description = "{variant}: OS, repulsive, Sr_repl 1e-4 .. 1e1 (half decades) x gamma0 x configuration, until steady (cap {cap} cycles)"
base = "case_os.toml"

[grid]
"flow.max_cycles" = [{cap}.0]
"flow.strain_amplitude" = {lst(gammas)}
{extra_cfg}"repulsion.sr" = {lst(SR)}
''')
        # adhesive: A (= F_r) per gamma0 for the same target Sr_attr: zip gamma0 with A. The quick
        # variant runs the adhesive OS cases on the bidisperse configuration only: they are the
        # dearest (aggregates, contacts), and both configurations do not fit the 2-hour budget
        adh_configs = configs if variant == "full" else configs[:1]
        adh_cfg = f'"system.configuration" = {lst(adh_configs)}\n'
        g_zip = [g for g in gammas for _ in SR]
        a_zip = [hamaker(g, s) for g in gammas for s in SR]
        write(f"{variant}_os_adhesive.toml", header + f'''description = "{variant}: OS, adhesive (F_r = A), target Sr_attr 1e-4 .. 1e1 x gamma0 x configuration{'' if variant == 'full' else ' (bidisperse)'}, until steady (cap {cap} cycles)"
base = "case_os.toml"
# A = b gamma0 omega / (k_a Sr_attr), k_a = 1 / (12 <h>^2 + 12 eps^2) = {K_A:.3f} at <h> = 0.07, eps = 0.1
# (targets {lst(SR)}); the measured Sr_attr uses each run's median gap

[grid]
"flow.max_cycles" = [{cap}.0]
{adh_cfg}
[zip]
"flow.strain_amplitude" = {lst(g_zip)}
"attraction.hamaker" = {lst(a_zip)}
"repulsion.force" = {lst(a_zip)}
''')
        strain = 6.0 if variant == "quick" else 20.0
        write(f"{variant}_ss_repulsive.toml", header + f'''description = "{variant}: SS (gamma_dot = 0.01), repulsive, Sr_repl 1e-4 .. 1e1 x configuration, strain {strain:g}"
base = "case_ss.toml"

[grid]
"flow.strain" = [{strain}]
{extra_cfg}"repulsion.sr" = {lst(SR)}
''')
        a_ss = [hamaker(0.1, s) for s in SR]  # the forces of the gamma0 = 0.1 OS series (gamma0 omega = 0.01)
        write(f"{variant}_ss_adhesive.toml", header + f'''description = "{variant}: SS (gamma_dot = 0.01), adhesive (F_r = A), the forces of the gamma0 = 0.1 OS series x configuration, strain {strain:g}"
base = "case_ss.toml"

[grid]
"flow.strain" = [{strain}]
{extra_cfg}
[zip]
"attraction.hamaker" = {lst(a_ss)}
"repulsion.force" = {lst(a_ss)}
''')
        print(f"{variant}: {n_os} OS cases per force kind, {len(configs) * len(SR)} SS cases per force kind")
    write_law(header)


#: The relaxation-law study: gamma0 x Sr_repl 1e-4 .. 1e-1 (half decades) x packing.
LAW_GAMMAS = [0.02, 0.05, 0.1, 0.2]
LAW_SR = SR[:7]
LAW_SEEDS = [1, 2, 3]


def write_law(header: str) -> None:
    """law_os_repulsive.toml (three random packings per point, system.seed 1-3 of the
    project's packing protocol) and law_os_repulsive_paper.toml (the paper's bidisperse
    file, a fourth, separate series). Sr_repl varies slowest, so a sweep interrupted part-way
    (or run with few workers) has finished the cheap, fast-relaxing low-Sr points first."""
    n = len(LAW_GAMMAS) * len(LAW_SR)
    write("law_os_repulsive.toml", header + f'''description = "law: OS, repulsive, Sr_repl 1e-4 .. 1e-1 (half decades) x gamma0 x 3 random packings, to the absorbing state or 2000 cycles"
base = "case_law.toml"

[grid]
"repulsion.sr" = {lst(LAW_SR)}
"flow.strain_amplitude" = {lst(LAW_GAMMAS)}
"system.seed" = {lst(LAW_SEEDS)}
''')
    write("law_os_repulsive_paper.toml", header + f'''description = "law: OS, repulsive, Sr_repl 1e-4 .. 1e-1 (half decades) x gamma0 on the paper's bidisperse file, to the absorbing state or 2000 cycles"
base = "case_law_paper.toml"

[grid]
"repulsion.sr" = {lst(LAW_SR)}
"flow.strain_amplitude" = {lst(LAW_GAMMAS)}
''')
    print(f"law: {n * len(LAW_SEEDS)} cases on random packings, {n} on the paper's file")


if __name__ == "__main__":
    main()
