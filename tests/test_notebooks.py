"""Every notebook runs top to bottom on a small grid, so a change that breaks one fails CI."""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("GPIJAX_NB_RES", "7x7x8")
    monkeypatch.setenv("GPIJAX_NB_CONTROLS", "3x5")
    monkeypatch.setenv("GPIJAX_NB_SEEDS", "2")
    monkeypatch.setenv("GPIJAX_NB_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        "commit notebooks with cleared outputs"
    )
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    assert list(tmp_path.glob("*.png")), "the notebook wrote no figure"


def test_there_are_three_notebooks():
    assert len(NOTEBOOKS) == 3
    assert os.path.exists(NOTEBOOKS[0])
