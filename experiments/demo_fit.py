"""How closely does a trained policy's action follow the demonstrations it was trained on? For each run
folder: on the dataset's successful episodes (the demos the margin loss and BC see) and on its failed ones,
the fraction of steps where the action's coarsest bin differs from the demonstrated one in some action dim,
and the mean |action - demonstrated| at k = 0 (actions scaled to [-1, 1] with the dataset's min / max, as
CQN-AS scales them). A policy that fits its demos this closely but acts far worse than BC fails
closed-loop, not in fitting.

- a cqnas-train run (train_config.json + policy/): the critic's greedy action
  (cqnas_lerobot.analysis.critic_probe does the read-out; the notebook draws it per step);
- a campaign ACT run (train/checkpoints/last/pretrained_model): the first action of ACT's predicted chunk
  on every frame, binned with the CQN-AS codec (--bins, the critics' B).

    .venv/bin/python experiments/demo_fit.py "outputs/experiments/offline_phase/runs/state K=4/recipe/pick-place-v3/seed0"
    .venv/bin/python experiments/demo_fit.py outputs/experiments/campaign/noisy/runs/state/act/pick-place-v3/seed3
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


ACT_POLICY = Path("train/checkpoints/last/pretrained_model")  # in a campaign ACT run folder


def demo_fit(run_dir: Path, bins: int = 5) -> dict:
    """{"run", then per "demos" / "failed": episodes, coarse-bin disagreement, mean action gap at k = 0}."""
    import torch

    torch.set_num_threads(1)
    config = run_dir / "train_config.json"
    if (run_dir / ACT_POLICY / "config.json").is_file():
        table = act_table(run_dir / ACT_POLICY, bins)
    elif config.is_file() and (run_dir / "policy").is_dir():
        from cqnas_lerobot.analysis.critic_probe import load_policy, probe_table

        table = probe_table(
            *load_policy(run_dir / "policy"), _dataset(json.loads(config.read_text())["dataset"])
        )
    else:
        raise SystemExit(
            f"demo_fit: {run_dir} is neither a finished cqnas-train run (train_config.json + policy/) nor a "
            f"campaign ACT run ({ACT_POLICY}/)"
        )
    out = {"run": str(run_dir)}
    for name, rows in (("demos", table[table.success]), ("failed", table[~table.success])):
        out[name] = {
            "episodes": len(rows),
            "coarse_disagree": float(rows.disagree_fraction.mean()) if len(rows) else float("nan"),
            "action_gap": float(rows.action_gap_k0_mean.mean()) if len(rows) else float("nan"),
        }
    return out


def _dataset(options: dict):
    from cqnas_lerobot.data.dataset_config import DatasetConfig
    from cqnas_lerobot.data.loader import load_dataset

    return load_dataset(DatasetConfig(**options))


def act_training_data(policy_dir: Path):
    """The dataset lerobot-train's ACT was trained on, every episode (its train_config names it)."""
    options = json.loads((policy_dir / "train_config.json").read_text())["dataset"]
    where = {"repo_id": options["repo_id"], "root": options["root"]}
    return _dataset({**where, "camera_keys": [], "state_key": "observation.state"})


def act_table(policy_dir: Path, bins: int):
    """Per episode of ACT's training dataset (all of it, the failed episodes too): the share of steps whose
    first chunk action falls in another coarse bin than the demonstrated one in some dim, and the mean
    action gap; the same columns as critic_probe.probe_table."""
    import numpy as np
    import pandas as pd
    import torch
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

    from cqnas_lerobot.data.loader import policy_stats
    from cqnas_lerobot.policy import codec

    data = act_training_data(policy_dir)
    policy = ACTPolicy.from_pretrained(policy_dir).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    with torch.no_grad():  # the campaign's state ACT reads the state twice (environment_state is a copy)
        first = [
            post(policy.predict_action_chunk(pre({OBS_STATE: s, OBS_ENV_STATE: s}))[:, 0])
            for s in torch.tensor(data.states).split(256)
        ]
    stats = policy_stats(data)[ACTION]
    low, high = (torch.as_tensor(stats[k]) for k in ("min", "max"))

    def scaled(a: torch.Tensor) -> torch.Tensor:
        return (2 * (a - low) / (high - low) - 1).clamp(-1.0, 1.0)

    act, demo = scaled(torch.cat(first).float()), scaled(torch.from_numpy(data.actions))
    differs = (codec.encode(act, 1, bins)[0] != codec.encode(demo, 1, bins)[0]).any(-1).numpy()
    gap = (act - demo).abs().mean(-1).numpy()
    episode = np.repeat(np.arange(len(data.episode_lengths)), data.episode_lengths)
    frame = pd.DataFrame({"episode": episode, "differs": differs, "gap": gap}).groupby("episode").mean()
    success = data.episode_success.astype(bool)
    return pd.DataFrame(
        {
            "disagree_fraction": frame.differs.values,
            "action_gap_k0_mean": frame.gap.values,
            "success": success,
        }
    )


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "runs", nargs="+", type=Path, help="cqnas-train run folders (with policy/), ACT run folders"
    )
    p.add_argument("--bins", type=int, default=5, help="coarse bins for ACT's actions (the critics' B)")
    args = p.parse_args(argv)
    fits = [demo_fit(run, args.bins) for run in args.runs]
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
