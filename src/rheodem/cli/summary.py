"""Short end-of-run summary printed by ``rheodem run`` (viscosity or complex viscosity)."""

from __future__ import annotations

import json
from pathlib import Path


def print_summary(run_dir: Path, quiet: bool = False) -> None:
    """Print the measured viscosity (SS) or complex viscosity (OS) of a finished run."""
    meta = json.loads((run_dir / "run.json").read_text())
    try:
        from rheodem.analysis.summary import summarize_run  # issue-4 analysis, when present
    except ImportError:
        summarize_run = None
    if summarize_run is not None:
        print(summarize_run(run_dir))
        return
    import numpy as np
    data = np.genfromtxt(run_dir / "stress.csv", delimiter=",", names=True)
    flow = meta["config"]["flow"]
    half = len(data) // 2
    if flow["type"] == "steady":
        eta = data["sxy"][half:] / data["rate"][half:]
        print(f"{run_dir}: eta_r = {eta.mean():.4g} (mean over the second half of the run)")
    else:
        print(f"{run_dir}: finished {flow['cycles']:g} cycles (install the analysis for eta*)")
