"""notebooks/results.ipynb executes top to bottom (nbclient), so it cannot rot unnoticed."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "results.ipynb"


def test_notebook_is_committed_without_outputs() -> None:
    nbformat = pytest.importorskip("nbformat")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert code and all(not cell.outputs and cell.execution_count is None for cell in code)


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    # The kernel inherits the environment: every file the notebook writes goes under tmp_path.
    monkeypatch.setenv("UNDEMON_NOTEBOOK_DIR", str(tmp_path))
    # About 2 minutes on an idle machine; the per-cell limit is generous because the training cell can
    # take ten times longer on a shared, saturated CPU.
    client = nbclient.NotebookClient(
        notebook, timeout=2400, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    )
    client.execute()

    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    assert not [output for output in outputs if output.output_type == "error"]
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    # input, reconstruction grid, predicted disparity, trajectory
    assert len(images) == 4
    tables = [
        output["data"]["text/markdown"] for output in outputs if "text/markdown" in output.get("data", {})
    ]
    assert len(tables) == 1 and "train set mean" in tables[0] and "Abs Rel" in tables[0]
    assert (tmp_path / "run" / "metrics.json").is_file()
    assert (tmp_path / "eval_odometry" / "trajectory_09.png").is_file()
