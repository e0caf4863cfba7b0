"""Checkpoints from before manifests kept their training state in a pickle, `training_state.pt`: reading a
pickle can run any code it holds, so a run folder from someone else (a shared drive, a hub upload) is not
read by default. `--trust_checkpoint=true` converts one once to the current format (checkpoint.py).

Even then the pickle is read with torch's weights-only unpickler, allowed only the numpy array type the old
RNG state holds: a pickle that holds anything else (code to run) is refused, not run.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import random
import shutil

import numpy as np
import torch
from lerobot.utils.random_utils import get_rng_state, set_rng_state
from safetensors import safe_open

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import checkpoint_manifest as manifest

log = logging.getLogger("cqnas-train")

# What the old state holds besides tensors and Python values: numpy's global RNG state (a uint32 array).
_NUMPY_ARRAY = [np._core.multiarray._reconstruct, np.ndarray, np.dtype, np.dtypes.UInt32DType]
_NUMPY_1_NAMES = [(np._core.multiarray._reconstruct, "numpy.core.multiarray._reconstruct")]


def refusal(folder) -> str:
    return (
        f"{folder} keeps its training state in {ckpt.LEGACY_STATE_FILE}, a pickle from an older cqnas-train, "
        f"and reading a pickle can run any code in it: if you trust this run folder, resume once with "
        f"--trust_checkpoint=true to convert it to safetensors + JSON; otherwise start a new run from its "
        f"weights with --policy.path={folder / ckpt.PRETRAINED_DIR}"
    )


def read_legacy(folder) -> dict:
    """The old state ({"state", "optimizer", "rng"}), read without running code."""
    path = folder / ckpt.LEGACY_STATE_FILE
    try:
        with torch.serialization.safe_globals(_NUMPY_ARRAY + _NUMPY_1_NAMES):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError) as exc:
        reason = " ".join(str(exc).split())[:300]
        raise UserError(
            f"{path} cannot be converted: it holds more than tensors and numbers (a pickle that would run "
            f"code?) or is damaged ({reason}); start a new run from its weights with "
            f"--policy.path={folder / ckpt.PRETRAINED_DIR}"
        ) from exc
    if not isinstance(state, dict) or not {"state", "optimizer", "rng"} <= set(state):
        raise UserError(f"{path} is not a cqnas-train training state (keys {list(state)[:5]})")
    return state


def _as_json(value):
    """The old counters and evaluation rows as JSON gives them back (a numpy number as a Python one)."""
    return json.loads(json.dumps(value, default=lambda x: x.item() if hasattr(x, "item") else str(x)))


def _set_global_rngs(rng: dict) -> None:
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy_global"])
    random.setstate(rng["python"])


def _check_loads(folder) -> None:
    """The weights and the buffer, which the old format did not hash: open them before hashing them."""
    with safe_open(folder / ckpt.PRETRAINED_DIR / "model.safetensors", framework="pt") as f:
        f.keys()
    with np.load(folder / ckpt.BUFFER_FILE, allow_pickle=False) as arrays:
        for key in arrays.files:
            arrays[key]


def convert(folder, optimizer) -> None:
    """Rewrite `folder`'s pickled training state as training_state/ (safetensors + JSON) and hash the whole
    checkpoint into its manifest; the pickle is removed only after that."""
    old = read_legacy(folder)
    _check_loads(folder)
    tmp, target = folder / f".tmp-{ckpt.TRAINING_STATE_DIR}", folder / ckpt.TRAINING_STATE_DIR
    for partial in (tmp, target):  # from a conversion cut short: the pickle is still the source
        shutil.rmtree(partial, ignore_errors=True)
    current = get_rng_state()
    try:
        _set_global_rngs(old["rng"])  # LeRobot's writer stores the process's RNGs: make them the old ones
        ckpt.write_training_state(
            tmp, optimizer, _as_json(old["state"]), old["rng"]["np_rng"], optim_state=old["optimizer"]
        )
    finally:
        set_rng_state(current)
    os.replace(tmp, target)
    manifest.write_manifest(folder, exclude={ckpt.LEGACY_STATE_FILE})
    (folder / ckpt.LEGACY_STATE_FILE).unlink()  # after the manifest: a kill before leaves a usable folder
    log.warning(
        "converted %s/%s (a pickle) to %s/ (safetensors + JSON), trusted with --trust_checkpoint=true; "
        "the pickle is removed",
        folder, ckpt.LEGACY_STATE_FILE, ckpt.TRAINING_STATE_DIR,
    )  # fmt: skip
