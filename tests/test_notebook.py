"""notebooks/results.ipynb is stored with its outputs (its figures read without running it) and still
executes top to bottom (nbclient), so it cannot rot unnoticed."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "results.ipynb"


def _outputs(notebook: Any) -> list[Any]:
    return [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]


def _check_outputs(notebook: Any) -> None:
    """What a reader must see: no error, the four figures and the metric table."""
    outputs = _outputs(notebook)
    assert not [output for output in outputs if output.output_type == "error"]
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    # input, reconstruction grid, predicted disparity, trajectory
    assert len(images) == 4
    tables = [
        output["data"]["text/markdown"] for output in outputs if "text/markdown" in output.get("data", {})
    ]
    assert len(tables) == 1 and "train set mean" in tables[0] and "Abs Rel" in tables[0]


def test_notebook_is_stored_with_its_outputs() -> None:
    nbformat = pytest.importorskip("nbformat")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    # Every cell ran, in order, in one session (python notebooks/execute.py).
    assert [cell.execution_count for cell in code] == list(range(1, len(code) + 1))
    _check_outputs(notebook)


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("nbformat")
    pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    spec = importlib.util.spec_from_file_location("execute", NOTEBOOK.parent / "execute.py")
    assert spec is not None and spec.loader is not None
    runner = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runner)
    # The kernel inherits the environment: every file the notebook writes goes under tmp_path.
    monkeypatch.setenv("UNDEMON_NOTEBOOK_DIR", str(tmp_path))
    notebook = runner.execute(NOTEBOOK)
    _check_outputs(notebook)
    assert (tmp_path / "run" / "metrics.json").is_file()
    assert (tmp_path / "eval_odometry" / "trajectory_09.png").is_file()
