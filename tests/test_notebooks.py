"""The notebooks in notebooks/ execute (nbclient, a real Jupyter kernel) in their reduced-size mode
(FLPEE_NOTEBOOK_QUICK=1), each from its own folder as Jupyter starts it; their cells assert what they show (e.g. the Pareto set against a brute-force
non-dominated filter, the selected design's overlay reproducing its power through the periodic solver)."""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="nbformat/nbclient/ipykernel come with the dev extra")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    monkeypatch.setenv("FLPEE_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError (with the cell and its traceback) if any cell fails
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]


def test_both_notebooks_are_there():
    assert {p.name for p in NOTEBOOKS} >= {"u_engine_cycle.ipynb", "pareto_front.ipynb"}
