"""Checkpoints that are never half-written: each is built in a temporary folder, then renamed into place.

<run>/checkpoints/<step>/   pretrained_model/ (LeRobot format: config.json, model.safetensors with the
                            target critic, processors), training_state.pt (optimizer, RNG states,
                            counters, eval history), online_buffer.npz
<run>/checkpoints/last      -> the newest complete one (a symlink switched atomically)

Only the newest `keep` are kept (each holds the whole online buffer): older ones are renamed to a hidden
name first, then deleted, so a kill mid-deletion never leaves a partial folder that looks like a checkpoint.
"""

from __future__ import annotations

import os
import random
import shutil
from pathlib import Path

import numpy as np
import torch

PRETRAINED_DIR = "pretrained_model"
STATE_FILE = "training_state.pt"
BUFFER_FILE = "online_buffer.npz"


def rng_state(np_rng: np.random.Generator) -> dict:
    return {
        "torch": torch.get_rng_state(),
        "numpy_global": np.random.get_state(),
        "python": random.getstate(),
        "np_rng": np_rng.bit_generator.state,
    }


def restore_rng_state(state: dict, np_rng: np.random.Generator) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy_global"])
    random.setstate(state["python"])
    np_rng.bit_generator.state = state["np_rng"]


def save_checkpoint(
    run_dir: Path,
    tag: str,
    policy,
    preprocessor,
    postprocessor,
    train_state: dict,
    buffer_arrays: dict,
    keep: int = 0,
) -> Path:
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final, tmp = root / tag, root / f".tmp-{tag}"
    shutil.rmtree(tmp, ignore_errors=True)
    pretrained = tmp / PRETRAINED_DIR
    policy.save_pretrained(pretrained)
    preprocessor.save_pretrained(pretrained)
    postprocessor.save_pretrained(pretrained)
    torch.save(train_state, tmp / STATE_FILE)
    np.savez(tmp / BUFFER_FILE, **buffer_arrays)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    link_tmp = root / ".last-tmp"
    link_tmp.unlink(missing_ok=True)
    link_tmp.symlink_to(tag)
    os.replace(link_tmp, root / "last")
    if keep:
        prune_checkpoints(root, keep)
    return final


def checkpoint_folders(root: Path) -> list[Path]:
    """Complete checkpoints, oldest first (tags are zero-padded update_envstep counters)."""
    return sorted(
        p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and not p.name.startswith(".")
    )


def prune_checkpoints(root: Path, keep: int) -> None:
    current = (root / "last").resolve()
    for old in checkpoint_folders(root)[:-keep]:
        if old.resolve() == current:
            continue
        doomed = root / f".deleting-{old.name}"
        os.replace(old, doomed)
        shutil.rmtree(doomed, ignore_errors=True)
    for leftover in root.glob(".deleting-*"):  # from a kill during an earlier deletion
        shutil.rmtree(leftover, ignore_errors=True)


def latest_checkpoint(run_dir: Path) -> Path | None:
    last = Path(run_dir) / "checkpoints" / "last"
    return last.resolve() if last.exists() else None


def load_counters(checkpoint: Path) -> dict:
    """The run's counters and evaluation history in a checkpoint (update, env_step, evals, ...)."""
    return torch.load(checkpoint / STATE_FILE, weights_only=False)["state"]


def load_training_state(checkpoint: Path) -> tuple[dict, dict[str, np.ndarray]]:
    state = torch.load(checkpoint / STATE_FILE, weights_only=False)
    with np.load(checkpoint / BUFFER_FILE) as arrays:
        buffer = {k: arrays[k] for k in arrays.files}
    return state, buffer
