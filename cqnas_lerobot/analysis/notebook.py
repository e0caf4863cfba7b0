"""Execute notebooks/demo_analysis.ipynb top to bottom with nbclient (the notebook test and
notebooks/run_notebook.py), and read back which figures it produced.

Figure cells carry a `figure:<name>` tag; `figure_outputs` maps each such name to whether the cell shows a
PNG.
"""

from __future__ import annotations

import os
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "demo_analysis.ipynb"
FIGURE_TAG = "figure:"


def execute_notebook(
    path: str | Path = NOTEBOOK,
    out: str | Path | None = None,
    env: dict[str, str] | None = None,
    timeout: int = 600,
    kernel_name: str = "python3",
):
    """Run every cell in a fresh kernel (this interpreter's python3 kernel), with the notebook's folder as
    the working directory and `env` added to this process's environment. Raises
    nbclient.exceptions.CellExecutionError on the first failing cell. Writes the executed notebook to `out`
    if given; returns it."""
    import nbformat
    from nbclient import NotebookClient

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        timeout=timeout,
        kernel_name=kernel_name,
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute(env={**os.environ, **(env or {})})
    if out is not None:
        nbformat.write(nb, out)
    return nb


def figure_outputs(nb) -> dict[str, bool]:
    """name -> the cell tagged `figure:<name>` has an image/png output."""
    found: dict[str, bool] = {}
    for cell in nb.cells:
        for tag in cell.get("metadata", {}).get("tags", []):
            if tag.startswith(FIGURE_TAG):
                found[tag[len(FIGURE_TAG) :]] = any(
                    "image/png" in o.get("data", {}) for o in cell.get("outputs", [])
                )
    return found


def cell_errors(nb) -> list[str]:
    """The ename: evalue of every error output (an executed notebook has none)."""
    return [
        f"{o.get('ename')}: {o.get('evalue')}"
        for cell in nb.cells
        for o in cell.get("outputs", [])
        if o.get("output_type") == "error"
    ]
