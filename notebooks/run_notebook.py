"""Execute notebooks/demo_analysis.ipynb top to bottom and store it with its outputs (in place by default).

    .venv/bin/python notebooks/run_notebook.py                      # inputs: outputs/nb (make_demo_analysis_inputs.py)
    CQNAS_NB_RUNS=outputs/train/my_runs .venv/bin/python notebooks/run_notebook.py --out /tmp/mine.ipynb

The notebook's parameters come from CQNAS_NB_* environment variables (see its first cells).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from cqnas_lerobot.analysis.notebook import NOTEBOOK, cell_errors, execute_notebook, figure_outputs  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--notebook", type=Path, default=NOTEBOOK)
    p.add_argument("--out", type=Path, default=None, help="default: overwrite --notebook")
    p.add_argument("--timeout", type=int, default=600, help="seconds per cell")
    a = p.parse_args()
    t0 = time.perf_counter()
    nb = execute_notebook(a.notebook, a.out or a.notebook, timeout=a.timeout)
    figures = figure_outputs(nb)
    print(f"executed in {time.perf_counter() - t0:.0f}s -> {a.out or a.notebook}")
    print("figures: " + ", ".join(f"{k}{'' if v else ' (MISSING)'}" for k, v in figures.items()))
    return 1 if cell_errors(nb) or not all(figures.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
