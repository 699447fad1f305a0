"""Self-contained HTML report of a run (figures embedded as base64 PNG, also saved as files).

:func:`write_report` analyses a run directory (:func:`rheodem.analysis.summary.analyze_run`)
and writes into the output directory: ``report.html``, ``summary.json`` and one PNG per
figure (stress signal, eta'/eta'' vs gamma_tot, Lissajous curves and the stroboscopic
activity in OS, stress
budget, gap histogram with <h>, 3-D hydrocluster snapshot).
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from rheodem.analysis.activity import read_activity  # noqa: E402
from rheodem.figures import run as plots  # noqa: E402
from rheodem.analysis.rheology import OscillatoryShearRheology  # noqa: E402
from rheodem.analysis.summary import RunAnalysis, analyze_run  # noqa: E402

__all__ = ["write_report", "figures"]


def figures(res: RunAnalysis) -> dict[str, Any]:
    """Figures of an analysis: ``{file stem: matplotlib Figure}`` in report order."""
    rh = res.rheology
    figs: dict[str, Any] = {}
    if rh is not None:  # a sequence of zero-rate or zero-stress segments has none
        figs["stress_signal"] = plots.plot_stress_signal(res.run.stress, rh)
    if isinstance(rh, OscillatoryShearRheology):
        figs["viscoelastic"] = plots.plot_viscoelastic(rh)
        figs["lissajous"] = plots.plot_lissajous(rh)
        act = read_activity(res.run.path)
        if act is not None and act["cycle"].size:
            cfg = res.run.meta.get("config") or {}
            figs["activity"] = plots.plot_activity(act, (cfg.get("analysis") or {}).get("activity_threshold", 0.01),
                                                   rh.eta_prime, 1.0 + 2.5 * float(res.run.volume_fraction))
    if rh is not None:
        figs["budget"] = plots.plot_budget(rh)
    if res.gaps is not None:
        figs["gap_histogram"] = plots.plot_gap_histogram(res.gaps)
    if res.clusters is not None and res.last_snapshot is not None:
        figs["hydroclusters"] = plots.plot_clusters_3d(res.last_snapshot, res.clusters)
    return figs


def write_report(run_dir: str | Path, out_dir: str | Path | None = None, **settings: Any) -> Path:
    """Analyse ``run_dir`` and write the report; returns the path of ``report.html``.

    Args:
        run_dir: the run directory.
        out_dir: where to write (default ``run_dir/report``); created if needed.
        settings: :class:`~rheodem.analysis.summary.RunAnalysis` settings (window, ...).
    """
    res = analyze_run(run_dir, **settings)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    summary = res.to_dict()
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
    blocks = []
    for name, fig in figures(res).items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        data = buf.getvalue()
        (out / f"{name}.png").write_bytes(data)
        b64 = base64.b64encode(data).decode("ascii")
        blocks.append(f'<figure><img alt="{name}" src="data:image/png;base64,{b64}">'
                      f"<figcaption>{html.escape(name.replace('_', ' '))}</figcaption></figure>")
    rows = []
    for key in ("flow", "n_particles", "volume_fraction", "n_cycles", "strain", "eta_r", "eta_r_err",
                "eta_prime", "eta_prime_err", "eta_double_prime", "eta_double_prime_err", "eta_star",
                "eta_star_err", "i3_i1", "steady", "median_gap", "sr_repl", "sr_attr", "mean_overlap",
                "contact_number", "largest_cluster_fraction", "spanning_fraction", "msd_one_lag", "reversible"):
        if key in summary and summary[key] is not None:
            v = summary[key]
            txt = f"{v:.5g}" if isinstance(v, float) else str(v)
            rows.append(f"<tr><th>{html.escape(key)}</th><td>{html.escape(txt)}</td></tr>")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>rheodem report: {html.escape(str(res.run.path))}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 70em; }}
pre {{ background: #f4f4f4; padding: 1em; overflow-x: auto; }}
table {{ border-collapse: collapse; }} th, td {{ border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; }}
figure {{ display: inline-block; margin: 0.5em; vertical-align: top; }} img {{ max-width: 100%; }}
figcaption {{ text-align: center; color: #555; }}
</style></head><body>
<h1>rheodem run report</h1>
<p>{html.escape(str(res.run.path))}</p>
<h2>Summary</h2>
<table>{''.join(rows)}</table>
<pre>{html.escape(res.format())}</pre>
<h2>Figures</h2>
{''.join(blocks)}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page)
    return path
