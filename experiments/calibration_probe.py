"""Does a trained critic value its own greedy sequence above what the demos achieved? Per cqnas-train run folder
(train_config.json + policy/): over every frame of the dataset's demo episodes, the critic's value of its greedy
sequence (finest level, first step, mean over action dims; cqnas_lerobot.analysis.critic_probe) against the
demo's Monte-Carlo return from that frame (the discounted return to the episode's end): the share of frames
where it lies above, and the mean and 90th percentile of the excess. Cal-QL's calibration (policy.calql_weight)
acts only where the excess is positive.

    .venv/bin/python experiments/calibration_probe.py outputs/experiments/proposals/noisy/runs/state/cqnas_k4_act_prior_pref/pick-place-v3/seed0
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def calibration(run_dir: Path) -> dict:
    import torch

    from cqnas_lerobot.analysis.critic_probe import load_policy, probe_episode
    from experiments.demo_fit import _dataset

    torch.set_num_threads(1)
    data = _dataset(json.loads((run_dir / "train_config.json").read_text())["dataset"])
    policy, pre = load_policy(run_dir / "policy")
    demos = [int(e) for e, ok in zip(data.episode_index, data.episode_success, strict=True) if ok]
    excess = np.concatenate(
        [(p.q_greedy[:, 0] - p.mc_return) for p in (probe_episode(policy, pre, data, e) for e in demos)]
    )
    return {"run": str(run_dir), "demo_frames": len(excess), "above_return": float((excess > 0).mean()),
            "excess_mean": float(excess.mean()), "excess_p90": float(np.percentile(excess, 90))}  # fmt: skip


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path, help="cqnas-train run folders")
    for run in parser.parse_args(argv).runs:
        print(json.dumps(calibration(run)))


if __name__ == "__main__":
    main()
