"""The research notebooks run top to bottom (nbclient, a fresh kernel each, in notebooks/)."""

from __future__ import annotations

import nbclient
import nbformat
import pytest

from tests.conftest import ROOT

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_the_five_notebooks_exist():
    assert [p.name for p in NOTEBOOKS] == ["01_assembly_algebra.ipynb", "02_ikea_pipeline.ipynb", "03_custom_factor.ipynb",
                                           "04_blocks_twin.ipynb", "05_blocks_experiment.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path):
    notebook = nbformat.read(path, as_version=4)
    stored = [bool(cell.outputs) for cell in notebook.cells if cell.cell_type == "code"]
    nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs if o.output_type == "error"]
    assert not errors
    printed = "".join(o.get("text", "") for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs)
    assert printed.strip(), "the notebook printed nothing"
    fresh = [bool(cell.outputs) for cell in notebook.cells if cell.cell_type == "code"]
    assert stored == fresh, "the stored notebook lacks outputs a fresh run makes: run it and save it with its outputs"
