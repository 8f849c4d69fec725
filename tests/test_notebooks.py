"""The analysis notebooks: committed executed on the real results (a reader sees the figures without
running anything), and each executes headless on the small example runs and draws its figures."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "analysis"
NOTEBOOKS = sorted(NB_DIR.glob("0*.ipynb"))


def _figures(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _errors(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]


def test_there_are_five_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_notebook_is_executed_with_its_figures(path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), "commit notebooks executed (make notebooks)"
    assert not _errors(nb) and _figures(nb) >= 1
    assert "example_runs" not in str(nb), "the committed notebook shows the tiny examples, not the real results"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes_and_plots_on_the_examples(path, monkeypatch, tmp_path):
    monkeypatch.setenv("LATENT_MPC_EXAMPLES", "1")
    nb = nbformat.read(path, as_version=4)
    for c in nb.cells:
        if c.cell_type == "code":
            c.outputs, c.execution_count = [], None
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    assert not _errors(nb)
    assert _figures(nb) >= 1, "a notebook shows at least one figure"
