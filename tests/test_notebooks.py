"""The tutorial notebook (examples/notebooks/): stored without outputs, and it runs headless
from top to bottom (nbclient, a fresh kernel), writing its runs, sweep and figures."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "examples" / "notebooks"
TUTORIAL = NOTEBOOKS / "tutorial.ipynb"


def test_the_notebooks_are_stored_without_outputs():
    notebooks = sorted(NOTEBOOKS.glob("*.ipynb"))
    assert TUTORIAL in notebooks
    for path in notebooks:
        nb = json.loads(path.read_text())
        for i, cell in enumerate(nb["cells"]):
            if cell["cell_type"] == "code":
                assert cell.get("outputs") == [], f"{path.name}: cell {i} has outputs (strip them)"
                assert cell.get("execution_count") is None, f"{path.name}: cell {i} has an execution count"
            assert not cell.get("attachments"), f"{path.name}: cell {i} has attachments"
        assert "widgets" not in nb.get("metadata", {}), f"{path.name}: widget state stored"


def test_the_tutorial_runs_headless(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    pytest.importorskip("distributed")
    monkeypatch.setenv("RHEODEM_TUTORIAL_DIR", str(tmp_path))
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    nb = nbformat.read(TUTORIAL, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError, naming the cell, if any cell fails
    print(f"tutorial notebook: {time.perf_counter() - t0:.1f} s")
    text = "\n".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
                     for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "4/4 finished" in text
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # eta per cycle, Lissajous, Fig. 2 at n, the budget
    run = tmp_path / "paper_case"
    assert json.loads((run / "run.json").read_text())["status"] == "finished"
    sweep = tmp_path / "sr_sweep" / "out"
    assert (sweep / "results.csv").exists() and (sweep / "cycles.csv").exists()
    for name in ("fig2_n.png", "budget.png"):
        assert (sweep / "figures" / name).stat().st_size > 10_000, name
