"""Export the trained policy as a LeRobot policy folder (+ model card) and optionally push it to the hub.

The folder loads with `CQNASPolicy.from_pretrained(dir)` and evaluates with
`lerobot-eval --policy.path=<dir> --env.type=...`.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import draccus

from cqnas_lerobot.cli_errors import UserError

CARD = """---
library_name: lerobot
tags: [lerobot, cqnas, robotics, reinforcement-learning, metaworld]
---
# CQN-AS policy: {task}

Coarse-to-fine Q-network with action sequences (Seo & Abbeel 2024), trained with
[cqnas_lerobot](https://pypi.org/project/lerobot-policy-cqnas/) (`pip install lerobot_policy_cqnas`).

| | |
|---|---|
| task | `{task}` (Meta-World v3 MT1, sparse success reward) |
| demonstrations | `{dataset}`: {episodes} episodes, {demos} successful |
| offline updates | {offline_steps} |
| online env steps | {online_steps} |
| action sequence K / levels x bins | {K} / {L} x {B} |
| success after offline phase | {offline_success} |
| success after online phase | {final_success} |

Evaluation: {eval_episodes} greedy episodes on held-out seeds (from {eval_seed}).

```bash
pip install lerobot_policy_cqnas
lerobot-eval --policy.path=<this repo or folder> --env.type=cqnas_metaworld --env.task={task} --eval.n_episodes=10 --eval.batch_size=1
```
"""


def export_policy(out_dir: Path, policy, preprocessor, postprocessor, train_cfg, summary: dict) -> Path:
    """Write the policy folder atomically (temporary folder, then rename)."""
    out_dir = Path(out_dir)
    tmp = out_dir.with_name(f".tmp-{out_dir.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    preprocessor.save_pretrained(tmp)
    postprocessor.save_pretrained(tmp)
    with open(tmp / "train_config.json", "w") as f, draccus.config_type("json"):
        draccus.dump(train_cfg, f, indent=2)
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
    (tmp / "README.md").write_text(CARD.format(**summary))
    shutil.rmtree(out_dir, ignore_errors=True)
    os.replace(tmp, out_dir)
    return out_dir


def push_policy(folder: Path, repo_id: str, private: bool | None = None) -> str:
    """Upload the exported folder with huggingface_hub. When the hub cannot be reached (offline mode, no
    network, no token, refused), one line says where the export is and the command that pushes it later."""
    import httpx
    from huggingface_hub import HfApi
    from huggingface_hub.errors import HfHubHTTPError, LocalTokenNotFoundError, OfflineModeIsEnabled

    try:
        api = HfApi()
        repo = api.create_repo(repo_id=repo_id, private=private, exist_ok=True).repo_id
        api.upload_folder(
            repo_id=repo,
            folder_path=folder,
            repo_type="model",
            commit_message="Upload CQN-AS policy (cqnas-train)",
        )
    except (OfflineModeIsEnabled, LocalTokenNotFoundError, HfHubHTTPError, httpx.HTTPError, OSError) as err:
        reason = str(err).splitlines()[0] if str(err) else ""
        raise UserError(
            f"push to the hub as '{repo_id}' failed ({type(err).__name__}: {reason}); the export is on disk at "
            f"{folder}: push it later with `hf upload {repo_id} {folder}` (after `hf auth login`, online)"
        ) from err
    return f"https://huggingface.co/{repo}"
