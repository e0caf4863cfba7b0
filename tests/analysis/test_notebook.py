"""notebooks/demo_analysis.ipynb runs top to bottom (nbclient, a fresh kernel) on a tiny generated dataset
per preset and a tiny cqnas-train run, and shows every figure."""

import re

import pytest

from cqnas_lerobot.analysis.notebook import NOTEBOOK, cell_errors, execute_notebook, figure_outputs

FIGURES = {"episodes", "presets", "spectra", "frames", "actions", "critic", "probe_vs_noise", "learning_curves",
           "training_metrics", "campaign", "overview"}  # fmt: skip


@pytest.mark.slow
def test_notebook_runs_and_shows_every_figure(notebook_inputs, tmp_path):
    datasets = notebook_inputs["datasets"]
    fig_dir = tmp_path / "figures"
    env = {
        "CQNAS_NB_DATASETS": ",".join(f"{name}={root}" for name, root in datasets.items()),
        "CQNAS_NB_RUNS": str(notebook_inputs["out"] / "runs"),
        "CQNAS_NB_PROBE_DATASET": "noisy",
        "CQNAS_NB_EPISODE": "1",
        "CQNAS_NB_FIG_DIR": str(fig_dir),
        "CQNAS_NB_SAVE_ALL": "1",
    }
    nb = execute_notebook(NOTEBOOK, tmp_path / "executed.ipynb", env=env, timeout=300)
    assert cell_errors(nb) == []
    shown = figure_outputs(nb)
    assert set(shown) == FIGURES and all(shown.values()), shown
    for name in FIGURES - {"overview"}:
        assert (fig_dir / f"{name}.png").stat().st_size > 5000, name
    assert (fig_dir / "demo_analysis.png").stat().st_size > 20000
    text = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "1 runs: " in text and "policy " in text  # the run and its policy were found, not skipped
    found = re.search(r"(\d+) run records under results/campaign", text)
    assert found and int(found.group(1)) > 0, text[-2000:]  # the committed campaign records were read
