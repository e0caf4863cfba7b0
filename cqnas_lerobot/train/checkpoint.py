"""Checkpoints that are never half-written: each is built in a temporary folder, then renamed into place.

<run>/checkpoints/<step>/   pretrained_model/ (LeRobot format: config.json, model.safetensors with the
                            target critic, processors), training_state.pt (optimizer, RNG states,
                            counters, eval history), online_buffer.npz
<run>/checkpoints/last      -> the newest complete one (a symlink switched atomically)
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
    run_dir: Path, tag: str, policy, preprocessor, postprocessor, train_state: dict, buffer_arrays: dict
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
    return final


def latest_checkpoint(run_dir: Path) -> Path | None:
    last = Path(run_dir) / "checkpoints" / "last"
    return last.resolve() if last.exists() else None


def load_training_state(checkpoint: Path) -> tuple[dict, dict[str, np.ndarray]]:
    state = torch.load(checkpoint / STATE_FILE, weights_only=False)
    with np.load(checkpoint / BUFFER_FILE) as arrays:
        buffer = {k: arrays[k] for k in arrays.files}
    return state, buffer
