"""Every notebook runs top to bottom on a small grid and shows its figures inline."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = ("01_quickstart", "02_inside_gpi", "03_cec_vs_gpi")
NOTEBOOKS = [HERE / f"{name}.ipynb" for name in NAMES]


def image_outputs(nb) -> list[str]:
    """The MIME types of every inline image the executed notebook holds."""
    return [
        mime
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        for mime in out.get("data", {})
        if mime.startswith("image/")
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=NAMES)
def test_notebook_runs_and_shows_figures(path, tmp_path, monkeypatch):
    monkeypatch.setenv("GPIJAX_NB_RES", "7x7x8")
    monkeypatch.setenv("GPIJAX_NB_CONTROLS", "3x5")
    monkeypatch.setenv("GPIJAX_NB_SEEDS", "2")
    monkeypatch.setenv("GPIJAX_NB_OUT", str(tmp_path))
    monkeypatch.delenv("MPLBACKEND", raising=False)
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        "commit notebooks with cleared outputs"
    )
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    figures = sum(1 for c in nb.cells if c.cell_type == "code" and "fig" in c.source)
    shown = image_outputs(nb)
    assert shown, "the executed notebook shows no inline figure"
    assert len(shown) >= figures, (len(shown), figures)
    assert list(tmp_path.glob("*.png")), "the notebook wrote no figure file"


def test_the_notebooks_are_these():
    assert sorted(p.name for p in HERE.glob("*.ipynb")) == sorted(p.name for p in NOTEBOOKS)
