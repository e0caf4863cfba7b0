"""How closely does a trained policy's action follow the demonstrations it was trained on? For each run
folder: on the dataset's successful episodes (the demos the margin loss and BC see) and on its failed ones,
the fraction of steps where the action's coarsest bin differs from the demonstrated one in some action dim,
and the mean |action - demonstrated| at k = 0, then at sequence steps k = 1..3 against the demo's step t + k
(actions scaled to [-1, 1] with the dataset's min / max, as CQN-AS scales them). A policy that fits its
demos this closely but acts far worse than BC fails closed-loop, not in fitting.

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
from pathlib import Path

ACT_POLICY = Path("train/checkpoints/last/pretrained_model")  # in a campaign ACT run folder
SEQUENCE_STEPS = 4  # action gaps reported at k = 0..3 (the campaign's K; ACT's chunk is longer)


def demo_fit(run_dir: Path, bins: int = 5) -> dict:
    """{"run", then per "demos" / "failed": episodes, coarse-bin disagreement, mean action gap at k = 0 and
    at every k up to SEQUENCE_STEPS}."""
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
            "action_gap_by_k": [
                float(rows[c].mean()) if len(rows) else float("nan") for c in _gap_columns(table)
            ],
        }
    return out


def _gap_columns(table) -> list[str]:
    """action_gap_k<k>_mean for k = 0 .. SEQUENCE_STEPS - 1, as far as the policy predicts."""
    return [c for k in range(SEQUENCE_STEPS) if (c := f"action_gap_k{k}_mean") in table]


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
    action gap of chunk step k against the demo's step t + k; the columns of critic_probe.probe_table."""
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
    steps = min(SEQUENCE_STEPS, policy.config.chunk_size)
    with torch.no_grad():  # the campaign's state ACT reads the state twice (environment_state is a copy)
        chunks = [
            policy.predict_action_chunk(pre({OBS_STATE: s, OBS_ENV_STATE: s}))[:, :steps]
            for s in torch.tensor(data.states).split(256)
        ]
    chunk = torch.stack([post(c) for c in torch.cat(chunks).unbind(1)], 1)  # [N, steps, D], env units
    stats = policy_stats(data)[ACTION]
    low, high = (torch.as_tensor(stats[k]) for k in ("min", "max"))

    def scaled(a: torch.Tensor) -> torch.Tensor:
        return (2 * (a - low) / (high - low) - 1).clamp(-1.0, 1.0)

    act, demo = scaled(chunk.float()), scaled(torch.tensor(data.actions))  # [N, steps, D], [N, D]
    differs = (codec.encode(act[:, 0], 1, bins)[0] != codec.encode(demo, 1, bins)[0]).any(-1).numpy()
    episode = np.repeat(np.arange(len(data.episode_lengths)), data.episode_lengths)
    columns = {"episode": episode, "disagree_fraction": differs}
    for k in range(steps):  # chunk step k at frame t against the demo's step t + k, inside the episode
        inside = np.append(episode[k:], np.full(k, -1)) == episode
        demo_k = torch.cat([demo[k:], demo.new_zeros(k, demo.shape[1])])
        columns[f"action_gap_k{k}_mean"] = np.where(
            inside, (act[:, k] - demo_k).abs().mean(-1).numpy(), np.nan
        )
    table = pd.DataFrame(columns).groupby("episode").mean().reset_index(drop=True)  # means skip the NaN
    return table.assign(success=data.episode_success.astype(bool))


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "runs", nargs="+", type=Path, help="cqnas-train run folders (with policy/), ACT run folders"
    )
    p.add_argument("--bins", type=int, default=5, help="coarse bins for ACT's actions (the critics' B)")
    args = p.parse_args(argv)
    fits = [demo_fit(run, args.bins) for run in args.runs]
    print("| run | successful demos: coarse bin differs / mean action gap | failed episodes: the same "
          "| successful demos: action gap at k = 0 / 1 / 2 / 3 |")  # fmt: skip
    print("| --- | --- | --- | --- |")
    for f in fits:
        cells = [
            f"{f[k]['coarse_disagree']:.2f} / {f[k]['action_gap']:.3f} ({f[k]['episodes']})"
            for k in ("demos", "failed")
        ]
        by_k = " / ".join(f"{g:.3f}" for g in f["demos"]["action_gap_by_k"])
        print(f"| {f['run']} | {cells[0]} | {cells[1]} | {by_k} |")
    return fits


if __name__ == "__main__":
    main()
