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


COMPLETE_MARKER = "README.md"  # the model card: the last file an export writes


def export_paths(out_dir: Path) -> tuple[Path, Path]:
    """(the new export being written, the previous export set aside while the new one is put in place)."""
    out_dir = Path(out_dir)
    return out_dir.with_name(f".tmp-{out_dir.name}"), out_dir.with_name(f".old-{out_dir.name}")


def repair_export(out_dir: Path) -> list[str]:
    """Put right what a kill during `export_policy` left (its two renames are not one step): a missing
    policy/ gets the complete new export if there is one, else the previous one set aside; then what is
    superseded (the set-aside previous export, an incomplete new one) is deleted. Returns what was done."""
    out_dir = Path(out_dir)
    tmp, old = export_paths(out_dir)
    done = []
    if not out_dir.exists():
        if (tmp / COMPLETE_MARKER).is_file():
            os.replace(tmp, out_dir)
            done.append(f"{out_dir} was missing (a stop while the export was replaced): put the complete new "
                        f"export {tmp.name}/ in its place")  # fmt: skip
        elif old.is_dir():
            os.replace(old, out_dir)
            done.append(f"{out_dir} was missing (a stop while the export was replaced): put the previous "
                        f"export back from {old.name}/")  # fmt: skip
    for leftover, what in ((old, "the previous export"), (tmp, "an unfinished export")):
        if leftover.exists() and out_dir.exists():
            shutil.rmtree(leftover, ignore_errors=True)
            done.append(f"deleted {leftover} ({what}, left by a stop during the export)")
    return done


def export_policy(out_dir: Path, policy, preprocessor, postprocessor, train_cfg, summary: dict) -> Path:
    """Write the policy folder, never leaving the run without one: the new export is written in a hidden
    folder, the previous one renamed aside, the new one renamed into place, and only then the previous one
    deleted (a kill in between leaves both, which `repair_export` sorts out at the next start)."""
    out_dir = Path(out_dir)
    repair_export(out_dir)
    tmp, old = export_paths(out_dir)
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    preprocessor.save_pretrained(tmp)
    postprocessor.save_pretrained(tmp)
    with open(tmp / "train_config.json", "w") as f, draccus.config_type("json"):
        draccus.dump(train_cfg, f, indent=2)
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
    (tmp / COMPLETE_MARKER).write_text(CARD.format(**summary))  # last: the export is complete
    if out_dir.exists():
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    shutil.rmtree(old, ignore_errors=True)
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
