"""Inputs of notebooks/demo_analysis.ipynb under outputs/nb/ (cqnas_lerobot.analysis.inputs):

- datasets/{clean,noisy,very_noisy}: drawer-open demos of the three noise presets, written by cqnas-datagen
  from datasets_cfg/metaworld_<preset>.yaml (84x84 corner2 + gripperPOV cameras, 39-dim state);
- runs/seed<s>: small state-only cqnas-train runs on the noisy dataset, one per seed.

    .venv/bin/python notebooks/make_demo_analysis_inputs.py     # defaults: 10 episodes, seeds 0 1
    .venv/bin/python notebooks/make_demo_analysis_inputs.py --only datasets

Measured on a shared 2-core machine (one thread): 2.5 min for the datasets, 5 min per run. What exists is
kept. Then execute the notebook (it reads these paths by default):

    .venv/bin/python notebooks/run_notebook.py
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "outputs" / "nb")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--max_steps", type=int, default=200)
    p.add_argument("--cameras", nargs="+", default=["corner2", "gripperPOV"])
    p.add_argument("--train_on", default="noisy", help="the preset the runs train on")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--offline_steps", type=int, default=200)
    p.add_argument("--online_steps", type=int, default=400)
    p.add_argument("--eval_freq", type=int, default=100)
    p.add_argument("--eval_episodes", type=int, default=4)
    p.add_argument("--only", choices=["datasets", "runs"], default=None)
    a = p.parse_args()

    import torch

    from cqnas_lerobot.analysis.inputs import dataset_root, make_datasets, make_runs

    torch.set_num_threads(1)
    if a.only != "runs":
        make_datasets(a.out, a.episodes, a.max_steps, cameras=tuple(a.cameras))
    if a.only != "datasets":
        make_runs(
            a.out,
            dataset_root(a.out, a.train_on),
            a.seeds,
            offline_steps=a.offline_steps,
            online_steps=a.online_steps,
            eval_freq=a.eval_freq,
            eval_episodes=a.eval_episodes,
        )


if __name__ == "__main__":
    main()
