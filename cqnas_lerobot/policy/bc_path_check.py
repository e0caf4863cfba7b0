"""`--policy.bc_policy_path` checked before LeRobot opens it, so that each wrong value gets its own one line.

LeRobot's own errors otherwise say the same words for different mistakes: a missing local folder and a valid
hub id while offline mode is on both come out as "not a LeRobot policy folder or hub id", and a CQN-AS export
given as the BC policy loads its config and then fails with `AttributeError: ... no attribute 'chunk_size'`.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

FLAG = "--policy.bc_policy_path"
BC_FOLDER = "bc_policy"  # = bc_prior.BC_FOLDER: where an exported CQN-AS + BC hybrid keeps its BC policy
HUB_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")  # namespace/name
TRUE = {"1", "on", "yes", "true"}


def offline_mode() -> bool:
    """HF_HUB_OFFLINE as huggingface_hub reads it (the environment now, or as it was at its import)."""
    if os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in TRUE:
        return True
    try:
        from huggingface_hub import constants
    except ImportError:
        return False
    return bool(constants.HF_HUB_OFFLINE)


def looks_like_hub_id(path: str) -> bool:
    return bool(HUB_ID.match(path)) and not path.startswith((".", "~"))


def _in_hub_cache(repo_id: str) -> bool:
    try:
        from huggingface_hub import try_to_load_from_cache
    except ImportError:
        return False
    try:
        return isinstance(try_to_load_from_cache(repo_id, "config.json"), str)
    except Exception:  # noqa: BLE001 - an unusable cache is a cache without it
        return False


def _check_folder(folder: Path, path: str) -> None:
    config_file = folder / "config.json"
    if not config_file.is_file():
        raise ValueError(
            f"{FLAG}={path} is a folder without config.json, not a LeRobot policy folder: point it at the "
            f"folder lerobot-train saved (<output_dir>/checkpoints/last/pretrained_model)"
        )
    try:
        config = json.loads(config_file.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(
            f"{FLAG}={path}: its config.json is not valid JSON ({type(err).__name__}): copy the policy folder "
            f"again"
        ) from err
    if isinstance(config, dict) and config.get("type") == "cqnas":
        inner = folder / BC_FOLDER
        fix = (
            f"to start from its BC policy, pass {FLAG}={inner}; to fine-tune the hybrid itself, pass "
            f"--policy.path={path}"
            if (inner / "config.json").is_file()
            else f"pass the BC policy (an ACT or Diffusion Policy folder), or --policy.path={path} to fine-tune "
            f"this CQN-AS policy"
        )
        raise ValueError(f"{FLAG}={path} is a cqnas export (a CQN-AS policy), not a BC policy: {fix}")


def check_bc_policy_path(path: str) -> None:
    """Raise ValueError, one line naming the flag, the value and the fix, for a value LeRobot cannot load as a
    BC policy: a cqnas export, a local path that does not exist, a folder without config.json, a hub id that
    offline mode keeps from being downloaded. A hub id while online is left to LeRobot (it says why itself)."""
    path = str(path)
    local = Path(path).expanduser()
    if local.is_dir():
        _check_folder(local, path)
        return
    if local.exists():
        raise ValueError(
            f"{FLAG}={path} is a file, not a policy folder: point it at the folder holding config.json and "
            f"model.safetensors"
        )
    # "outputs/act" is a hub id by its form; with a folder "outputs" here it is a local path that is missing
    if not looks_like_hub_id(path) or local.parent.is_dir() and local.parent != Path("."):
        raise ValueError(
            f"{FLAG}={path} does not exist (a local path, resolved from {Path.cwd()}): check the path (a "
            f"lerobot-train run keeps its policy in <output_dir>/checkpoints/last/pretrained_model)"
        )
    if offline_mode() and not _in_hub_cache(path):
        raise ValueError(
            f"{FLAG}={path}: no such local folder (from {Path.cwd()}), and as a hub id it is not in the local hub cache "
            f"while offline mode is on (HF_HUB_OFFLINE=1): unset HF_HUB_OFFLINE to download it, fetch it first "
            f"(`hf download {path}`, online), or pass a local policy folder"
        )
