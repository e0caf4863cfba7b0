"""<run>/train_config.json: written whole or not at all, and on a resume only once the resumed run has saved.

A resume with a larger budget used to rewrite train_config.json at its start, in place: a full disk then left
it truncated (the run could no longer be resumed through it), and a resume that stopped before its first
checkpoint left a record claiming a budget no checkpoint had run toward. Now a fresh run writes it through a
temporary file renamed into place; a resume stages the new config beside it (`PENDING_NAME`) and
checkpoint.save_checkpoint puts it in place once a checkpoint of the resumed run is complete.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import draccus

TRAIN_CONFIG_NAME = "train_config.json"  # = config.TRAIN_CONFIG_NAME (not imported: config imports resume)
PENDING_NAME = ".train_config.pending.json"


def _write_atomically(path: Path, cfg) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as f, draccus.config_type("json"):
            draccus.dump(cfg, f, indent=2)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_train_config(run_dir: Path, cfg, resume: bool = False) -> Path:
    """The run's config: in place for a new run; staged for a resume (put in place by the next checkpoint,
    `promote_pending`). Returns the path written."""
    run_dir = Path(run_dir)
    target = run_dir / (
        PENDING_NAME if resume and (run_dir / TRAIN_CONFIG_NAME).is_file() else TRAIN_CONFIG_NAME
    )
    _write_atomically(target, cfg)
    return target


def promote_pending(run_dir: Path) -> bool:
    """A staged config goes in place (one rename); True when there was one."""
    pending = Path(run_dir) / PENDING_NAME
    if not pending.is_file():
        return False
    os.replace(pending, Path(run_dir) / TRAIN_CONFIG_NAME)
    return True


def read_json(path: Path, flag: str) -> dict:
    """A JSON config file, or one line naming it (a truncated train_config.json: "is not valid JSON")."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{flag}={path} is not a text file ({err.reason}): point {flag} at a JSON config"
        ) from err
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        hint = ""
        if path.name == TRAIN_CONFIG_NAME and (path.parent / "policy" / TRAIN_CONFIG_NAME).is_file():
            hint = f"; the run's export holds a copy: {path.parent / 'policy' / TRAIN_CONFIG_NAME}"
        cut = "" if text.rstrip().endswith("}") else " (it ends mid-way: cut short?)"
        raise ValueError(
            f"{flag}={path} is not valid JSON{cut}: {err.msg} (line {err.lineno}, column {err.colno}): "
            f"repair it, or point {flag} at another config{hint}"
        ) from err
    if not isinstance(data, dict):
        raise ValueError(f"{flag}={path} holds a JSON {type(data).__name__}, not a config object: point {flag} "
                         f"at a config file")  # fmt: skip
    return data
