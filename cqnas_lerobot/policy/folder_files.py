"""The files a saved CQN-AS policy folder needs, checked before LeRobot opens them.

A folder copied in part (config.json without model.safetensors, a processor's normaliser state left behind)
otherwise fails inside LeRobot with a raw FileNotFoundError traceback from safetensors, after lerobot-eval
has built its envs. Checked here, the one-line reason names every missing file and the fix.
"""

from __future__ import annotations

import json
from pathlib import Path

WEIGHTS = "model.safetensors"
PROCESSORS = ("policy_preprocessor.json", "policy_postprocessor.json")


def missing_files(folder: Path) -> list[str]:
    """Names of the files `folder` lacks: the weights, and the state files its processors' steps name."""
    missing = [] if (folder / WEIGHTS).is_file() else [WEIGHTS]
    for name in PROCESSORS:
        path = folder / name
        if not path.is_file():
            continue  # a folder saved without processors: LeRobot builds them from the config
        try:
            steps = json.loads(path.read_text()).get("steps", [])
        except ValueError:
            continue  # LeRobot reports a broken processor file itself
        missing += [
            s["state_file"] for s in steps if s.get("state_file") and not (folder / s["state_file"]).is_file()
        ]
    return missing


def check_policy_folder(path) -> None:
    """A local policy folder must hold its weights (hub ids are fetched by LeRobot, which names them)."""
    folder = Path(path)
    if not folder.is_dir() or not (missing := missing_files(folder)):
        return
    what = " and ".join(
        w for w, hit in (("weights", WEIGHTS in missing), ("normaliser state", missing != [WEIGHTS])) if hit
    )
    raise FileNotFoundError(
        f"policy folder {folder} lacks {', '.join(missing)} (the policy's {what}): copy the whole folder "
        f"again, or point --policy.path at a complete one (cqnas-train exports <run>/policy; each checkpoint "
        f"holds <run>/checkpoints/<tag>/pretrained_model)"
    )
