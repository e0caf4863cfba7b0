"""How closely does a trained critic's greedy action follow the demonstrations it was trained on? For each
cqnas-train run folder: on the dataset's successful episodes (the demos the margin loss sees) and on its
failed ones, the fraction of (step, action dim) where the greedy coarsest bin differs from the
demonstrated one, and the mean |greedy - demonstrated| action at k = 0 (actions in [-1, 1]). A critic
that fits its demos this closely but acts far worse than BC fails closed-loop, not in fitting.
(cqnas_lerobot.analysis.critic_probe does the read-out; the notebook draws it per step.)

    .venv/bin/python experiments/demo_fit.py "outputs/experiments/offline_phase/runs/state K=4/recipe/pick-place-v3/seed0"
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def demo_fit(run_dir: Path) -> dict:
    """{"run", then per "demos" / "failed": episodes, coarse-bin disagreement, mean action gap at k = 0}."""
    import torch

    from cqnas_lerobot.analysis.critic_probe import load_policy, probe_table
    from cqnas_lerobot.data.dataset_config import DatasetConfig
    from cqnas_lerobot.data.loader import load_dataset

    torch.set_num_threads(1)
    config = run_dir / "train_config.json"
    if not config.is_file() or not (run_dir / "policy").is_dir():
        raise SystemExit(
            f"demo_fit: {run_dir} is not a finished cqnas-train run (train_config.json + policy/)"
        )
    data = load_dataset(DatasetConfig(**json.loads(config.read_text())["dataset"]))
    table = probe_table(*load_policy(run_dir / "policy"), data)
    out = {"run": str(run_dir)}
    for name, rows in (("demos", table[table.success]), ("failed", table[~table.success])):
        out[name] = {
            "episodes": len(rows),
            "coarse_disagree": float(rows.disagree_fraction.mean()) if len(rows) else float("nan"),
            "action_gap": float(rows.action_gap_k0_mean.mean()) if len(rows) else float("nan"),
        }
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="cqnas-train run folders (with policy/)")
    fits = [demo_fit(run) for run in p.parse_args(argv).runs]
    print("| run | successful demos: coarse bin differs / mean action gap | failed episodes: the same |")
    print("| --- | --- | --- |")
    for f in fits:
        cells = [
            f"{f[k]['coarse_disagree']:.2f} / {f[k]['action_gap']:.3f} ({f[k]['episodes']})"
            for k in ("demos", "failed")
        ]
        print(f"| {f['run']} | {cells[0]} | {cells[1]} |")
    return fits


if __name__ == "__main__":
    main()
