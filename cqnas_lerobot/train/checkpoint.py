"""Checkpoints that are never half-written and never run code when read.

<run>/checkpoints/<update>_<env_step>/
    pretrained_model/   LeRobot format: config.json, model.safetensors (target critic included), processors
    training_state/     optimizer_state.safetensors + optimizer_param_groups.json, rng_state.safetensors
                        (LeRobot's own helpers and file names), run_state.json (counters, evaluation history,
                        the trainer's numpy Generator)
    online_buffer.npz   the online replay (plain arrays, read without pickle)
    manifest.json       every file's size and sha256, written last (checkpoint_manifest.py)
<run>/checkpoints/last  -> the newest one written (a symlink, switched atomically)

Each is built in a hidden temporary folder, then renamed into place. Resume takes the newest folder whose
manifest verifies (`newest_usable`), so a damaged newest checkpoint falls back to the one before it. Only the
newest `keep` are kept (each holds the whole online buffer): older ones are renamed to a hidden name first,
then deleted, so a kill mid-deletion never leaves a partial folder that looks like a checkpoint.
"""

from __future__ import annotations

import json
import os
import random
import shutil
from pathlib import Path

import numpy as np
from lerobot.optim.optimizers import load_optimizer_state, save_optimizer_state
from lerobot.utils.random_utils import load_rng_state, save_rng_state

from cqnas_lerobot.disk_errors import OutputWriteError, fix_for, write_failure
from cqnas_lerobot.train import checkpoint_manifest as manifest
from cqnas_lerobot.train.config_file import promote_pending

PRETRAINED_DIR = "pretrained_model"
TRAINING_STATE_DIR = "training_state"
RUN_STATE_FILE = "run_state.json"
BUFFER_FILE = "online_buffer.npz"
LEGACY_STATE_FILE = "training_state.pt"  # the pickle of checkpoints before manifests: refused, never read


def _is_plain(value) -> bool:
    """What JSON gives back unchanged (a tuple would come back a list, a numpy value not at all)."""
    if isinstance(value, dict):
        return all(isinstance(k, str) and _is_plain(v) for k, v in value.items())
    if isinstance(value, list):
        return all(_is_plain(v) for v in value)
    return value is None or type(value) in (str, int, float, bool)


def write_training_state(folder: Path, optimizer, run_state: dict) -> None:
    """Optimizer and the global RNGs (python, numpy, torch) as LeRobot stores them, and the run's state
    (RunState.state_dict(): counters, evaluation history, the trainer's Generator) as JSON."""
    folder.mkdir(parents=True, exist_ok=True)
    save_optimizer_state(optimizer, folder)
    save_rng_state(folder)
    run_state = {**run_state, "python_gauss_next": random.getstate()[2]}
    if not _is_plain(run_state):
        raise TypeError(f"the run state holds values JSON would not give back unchanged: {run_state}")
    (folder / RUN_STATE_FILE).write_text(json.dumps(run_state))


def save_checkpoint(
    run_dir: Path,
    tag: str,
    policy,
    preprocessor,
    postprocessor,
    optimizer,
    run_state: dict,
    buffer_arrays: dict,
    keep: int = 0,
) -> Path:
    root = Path(run_dir) / "checkpoints"
    final, tmp = root / tag, root / f".tmp-{tag}"
    try:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        pretrained = tmp / PRETRAINED_DIR
        policy.save_pretrained(pretrained)
        preprocessor.save_pretrained(pretrained)
        postprocessor.save_pretrained(pretrained)
        write_training_state(tmp / TRAINING_STATE_DIR, optimizer, run_state)
        np.savez(tmp / BUFFER_FILE, **buffer_arrays)
        manifest.write_manifest(tmp)  # last: the folder is a checkpoint only once every file is in it
    except Exception as err:
        if (failure := write_failure(err)) is None:
            raise
        shutil.rmtree(tmp, ignore_errors=True)  # the partial folder: it would only take space
        raise refused_write(run_dir, f"checkpoint {tag} in {root}", failure[0]) from err
    replaced = root / f".deleting-{tag}"
    if final.exists():  # the same counters saved again: out of the way first, deleted once replaced
        shutil.rmtree(replaced, ignore_errors=True)
        os.replace(final, replaced)
    os.replace(tmp, final)
    shutil.rmtree(replaced, ignore_errors=True)
    point_last_at(root, tag)
    promote_pending(run_dir)  # a resume's new config is the record once the resumed run has saved
    if keep:
        prune_checkpoints(root, keep)
    return final


def refused_write(run_dir: Path, what: str, reason: str) -> OutputWriteError:
    """One line: what could not be written and why, that the run is resumable, and the command."""
    run_dir = Path(run_dir)
    newest = latest_checkpoint(run_dir)
    goes_on = (
        f"it goes on from {newest.name}"
        if newest is not None
        else "no checkpoint yet: add --allow_fresh_start=true"
    )
    return OutputWriteError(
        f"could not write {what} ({reason}): {fix_for(reason)} (or move the run with its train_config.json), "
        f"then continue with `cqnas-train --config_path={run_dir / 'train_config.json'} --resume=true` "
        f"({goes_on})"
    )


def point_last_at(root: Path, tag: str) -> None:
    link_tmp = root / ".last-tmp"
    link_tmp.unlink(missing_ok=True)
    link_tmp.symlink_to(tag)
    os.replace(link_tmp, root / "last")


def checkpoint_folders(root: Path) -> list[Path]:
    """Checkpoint folders, oldest first (tags are zero-padded update_envstep counters), complete or not."""
    if not root.is_dir():
        return []
    return sorted(
        p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and not p.name.startswith(".")
    )


def is_legacy(folder: Path) -> bool:
    """Written before manifests: its training state is a pickle, which this version does not read."""
    return (folder / LEGACY_STATE_FILE).is_file() and not (folder / manifest.MANIFEST_FILE).exists()


def legacy_refusal(folder: Path) -> str:
    return (
        f"{folder} keeps its training state in {LEGACY_STATE_FILE}, a pickle from a cqnas-train before "
        f"checkpoint manifests, which this version does not read (a pickle can run code when read): start a "
        f"new run from its weights with --policy.path={folder / PRETRAINED_DIR}"
    )


def newest_usable(run_dir: Path) -> tuple[Path | None, list[tuple[str, str]]]:
    """The newest checkpoint that loads completely (its manifest verifies) or is in the legacy format (its
    reader decides), and the newer ones skipped, as (name, reason)."""
    skipped = []
    for folder in reversed(checkpoint_folders(Path(run_dir) / "checkpoints")):
        if is_legacy(folder):
            return folder, skipped
        reason = manifest.damage(folder)
        if reason is None:
            return folder, skipped
        skipped.append((folder.name, reason))
    return None, skipped


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint `--resume=true` continues from (None when there is none)."""
    return newest_usable(run_dir)[0]


def prune_checkpoints(root: Path, keep: int) -> None:
    current = (root / "last").resolve()
    complete = [p for p in checkpoint_folders(root) if (p / manifest.MANIFEST_FILE).exists() or is_legacy(p)]
    for old in complete[:-keep]:
        if old.resolve() == current:
            continue
        doomed = root / f".deleting-{old.name}"
        os.replace(old, doomed)
        shutil.rmtree(doomed, ignore_errors=True)
    for leftover in root.glob(".deleting-*"):  # from a kill during an earlier deletion
        shutil.rmtree(leftover, ignore_errors=True)


def read_run_state(checkpoint: Path) -> dict:
    return json.loads((checkpoint / TRAINING_STATE_DIR / RUN_STATE_FILE).read_text())


def load_counters(checkpoint: Path) -> dict:
    """The run's counters and evaluation history in a checkpoint (update, env_step, evals, ...)."""
    return read_run_state(checkpoint)["state"]


def load_training_state(checkpoint: Path, optimizer) -> tuple[dict, dict[str, np.ndarray]]:
    """Put the checkpoint's optimizer state into `optimizer` and its RNG states into the process's global
    RNGs; return (the run's state, for RunState.load_state_dict; the online buffer's arrays)."""
    folder = checkpoint / TRAINING_STATE_DIR
    run_state = read_run_state(checkpoint)
    load_optimizer_state(optimizer, folder)
    load_rng_state(folder)
    if (gauss := run_state.pop("python_gauss_next", None)) is not None:  # LeRobot's RNG file leaves it out
        version, internal, _ = random.getstate()
        random.setstate((version, internal, gauss))
    with np.load(checkpoint / BUFFER_FILE, allow_pickle=False) as arrays:
        buffer = {k: arrays[k] for k in arrays.files}
    return run_state, buffer
