"""Execute ``results.ipynb`` top to bottom and store it with its outputs (so its figures read on GitHub).

    python notebooks/execute.py            # or: nox -s notebook

Scratch files go to a temporary folder (``UNDEMON_NOTEBOOK_DIR``); the notebook is replaced atomically,
only when every cell ran without an error.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import nbclient
import nbformat

NOTEBOOK = Path(__file__).resolve().parent / "results.ipynb"


def execute(path: Path = NOTEBOOK) -> nbformat.NotebookNode:
    """The notebook at ``path`` executed in a kernel started in its folder (raises on a failing cell)."""
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        notebook, timeout=2400, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            # IPython shows a PIL image as both PNG and JPEG; one copy keeps the stored notebook small.
            if "image/png" in data:
                data.pop("image/jpeg", None)
    return notebook


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="undemon_notebook_") as scratch:
        os.environ["UNDEMON_NOTEBOOK_DIR"] = scratch
        notebook = execute()
    # Imported here: the project's atomic writer (temp file + rename), so a failed run leaves no partial file.
    from undemon.io import atomic_write_text

    atomic_write_text(NOTEBOOK, nbformat.writes(notebook) + "\n")
    print(f"wrote {NOTEBOOK} with its outputs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
