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
BC_FOLDER = "bc_policy"  # = bc_prior.BC_FOLDER: an exported hybrid's BC policy (its config.json points there)


def _bc_folder(folder: Path) -> str | None:
    """`bc_policy` when `folder`'s config.json says its BC prior is saved inside it (an exported hybrid)."""
    try:
        config = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return None  # LeRobot reports a missing or broken config.json itself
    return BC_FOLDER if isinstance(config, dict) and config.get("bc_policy_path") == BC_FOLDER else None


def missing_files(folder: Path) -> list[str]:
    """Names of the files `folder` lacks: the weights, the state files its processors' steps name, and an
    exported hybrid's BC policy (bc_policy/ and its weights)."""
    missing = [] if (folder / WEIGHTS).is_file() else [WEIGHTS]
    if (bc := _bc_folder(folder)) is not None:
        if not (folder / bc).is_dir():
            missing.append(f"{bc}/")
        else:
            missing += [f"{bc}/{name}" for name in missing_files(folder / bc)]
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


def check_export_in_place(folder: Path) -> None:
    """A run's policy/ missing while the export's hidden copies are there (a kill while cqnas-train replaced
    it): say where the complete export is and how to put it back."""
    aside = [p for p in (folder.with_name(f".tmp-{folder.name}"), folder.with_name(f".old-{folder.name}"))
             if (p / WEIGHTS).is_file()]  # fmt: skip
    if folder.exists() or not aside:
        return
    raise FileNotFoundError(
        f"policy folder {folder} does not exist: the run was stopped while its export was being replaced, and "
        f"the export is in {aside[0]}: rename it to {folder.name}, or run `cqnas-train "
        f"--config_path={folder.parent / 'train_config.json'} --resume=true`, which puts it back"
    )


def check_policy_folder(path) -> None:
    """A local policy folder must hold its weights (hub ids are fetched by LeRobot, which names them), and
    an exported hybrid its BC policy."""
    folder = Path(path)
    check_export_in_place(folder)
    if not folder.is_dir() or not (missing := missing_files(folder)):
        return
    bc_missing = [m for m in missing if m.startswith(f"{BC_FOLDER}/")]
    if bc_missing:
        raise FileNotFoundError(
            f"policy folder {folder} lacks {', '.join(bc_missing)}: it is a CQN-AS + BC prior hybrid and its "
            f"config.json says the BC policy is saved in {folder / BC_FOLDER} (cqnas-train exports it there): "
            f"copy the whole folder again (bc_policy/ included), or point --policy.path at a complete export"
        )
    what = " and ".join(
        w for w, hit in (("weights", WEIGHTS in missing), ("normaliser state", missing != [WEIGHTS])) if hit
    )
    raise FileNotFoundError(
        f"policy folder {folder} lacks {', '.join(missing)} (the policy's {what}): copy the whole folder "
        f"again, or point --policy.path at a complete one (cqnas-train exports <run>/policy; each checkpoint "
        f"holds <run>/checkpoints/<tag>/pretrained_model)"
    )
