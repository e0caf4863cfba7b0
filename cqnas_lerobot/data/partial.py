"""Reading the progress record cqnas-datagen keeps in a dataset it writes (meta/cqnas_datagen_progress.json),
so a loader can tell a dataset generation has not finished from a finished one and say how to finish it.
Generation writes the record and continues from it (cqnas_lerobot/datagen/resume.py)."""

from __future__ import annotations

import json
from pathlib import Path

PROGRESS_FILE = "meta/cqnas_datagen_progress.json"
UNFINISHED_FIX = (
    "rerun cqnas-datagen with the same arguments to finish it (it continues after the last episode)"
)


def read_progress(root: Path) -> dict | None:
    path = Path(root) / PROGRESS_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def unfinished_note(root: Path) -> str | None:
    """A line for a loader that opens a dataset cqnas-datagen has not finished (None when finished or not ours)."""
    progress = read_progress(root)
    if progress is None or progress["complete"]:
        return None
    n, target = len(progress["episodes"]), progress["config"].get("num_episodes")
    return f"{root} holds {n} of the {target} episodes cqnas-datagen was asked for (it stopped): {UNFINISHED_FIX}"
