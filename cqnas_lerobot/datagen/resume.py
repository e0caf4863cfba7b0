"""A cqnas-datagen dataset that survives a kill -9 and continues where it stopped.

LeRobot's writer keeps its parquet files open (their footers are written by `finalize()`), buffers the
episode metadata, and appends each episode's video to the previous one's file, so a process killed before
`finalize()` leaves files nothing can read. The writer therefore gives every episode its own data /
metadata / video file (LeRobot's file-size limits set to "full after one episode") and closes them after
each episode, what `finalize()` does (reopening the dataset with `LeRobotDataset.resume` instead costs
seconds per episode). Then it records, atomically, in the progress record (cqnas_lerobot/data/partial.py):
the generation config, the per-episode summary, the attempt counter (the next episode's seed), the files of
the complete episodes, and info.json / stats.json as they were then. When the dataset is finished LeRobot's
file-size limits are put back in info.json (for any later writer).

A kill at any moment therefore leaves either a finalised dataset matching the record, or one whose last,
interrupted episode wrote some files: `restore_complete_episodes` deletes those files and puts info.json /
stats.json back, so the dataset holds exactly the recorded episodes; generation continues with the next seed
(episodes are deterministic in their seed, so the result equals an uninterrupted run's).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.data.partial import PROGRESS_FILE, read_progress

EPISODE_DIRS = ("data", "videos", "meta/episodes")  # where LeRobot writes one file per finalised episode
# Fields that may change between runs on the same dataset (they do not change what an episode holds).
RESUMABLE_CHANGES = ("num_episodes", "max_attempts", "summary_path", "dataset")  # dataset: loader-side keys


def progress_to_continue(root: Path, config: dict) -> dict | None:
    """None for a new dataset; the progress record of one cqnas-datagen left unfinished (to continue);
    a one-line refusal for anything else (the folder is never touched then)."""
    if not root.exists():
        return None
    progress = read_progress(root)
    if progress is None:
        raise UserError(
            f"output root {root} already exists and is not a dataset cqnas-datagen can continue (no "
            f"{PROGRESS_FILE}): choose another --dataset.root (or --dataset.repo_id) or delete it"
        )
    done = len(progress["episodes"])
    if progress["complete"] and config["num_episodes"] <= progress["config"]["num_episodes"]:
        raise UserError(
            f"{root} is already a finished dataset of {done} episodes: choose another "
            f"--dataset.root, or pass --num_episodes larger than {done} (and its other arguments) to add "
            f"episodes to it"
        )
    if changes := config_changes(progress["config"], config):
        was = ", ".join(f"--{k}={progress['config'].get(k)}" for k in changes)
        raise UserError(
            f"{root} was started with other arguments ({was}): rerun with those to continue "
            f"it, or choose another --dataset.root"
        )
    if not done:  # nothing was finished: start it again from scratch (nothing is lost)
        shutil.rmtree(root)
        return None
    return progress


ONE_FILE_MB = 1e-9  # the writer's file-size limit: every episode starts new files
SIZE_KEYS = ("data_files_size_in_mb", "video_files_size_in_mb")


def one_file_per_episode(ds) -> None:
    """Every episode starts new data, metadata and video files (no file is appended to after it was closed)."""
    ds.meta.update_chunk_settings(data_files_size_in_mb=ONE_FILE_MB, video_files_size_in_mb=ONE_FILE_MB)


def lerobot_file_sizes(settings: dict) -> dict:
    """The chunk settings a dataset should record: its own, except the writer's one-file-per-episode limit
    (what a dataset this writer left unfinished carries), which becomes LeRobot's default."""
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB

    defaults = dict(
        zip(SIZE_KEYS, (DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB), strict=True)
    )
    return {k: defaults[k] if k in defaults and (v is None or v <= 1e-6) else v for k, v in settings.items()}


def record_file_sizes(root: Path, settings: dict) -> None:
    """meta/info.json says LeRobot's file sizes (`settings`), not the writer's limit, after every episode: a
    dataset killed or stopped before it is finished reads like a finished one (the writer keeps its limit in
    memory, so the next episode still starts new files)."""
    info_path = Path(root) / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    if all(info.get(k) == settings[k] for k in SIZE_KEYS if k in settings):
        return
    info.update({k: settings[k] for k in SIZE_KEYS if k in settings})
    tmp = info_path.with_name(info_path.name + ".tmp")
    tmp.write_text(json.dumps(info, indent=4))
    os.replace(tmp, info_path)


def close_episode_files(ds) -> None:
    """Write the just-saved episode's parquet footers, as `LeRobotDataset.finalize()` does at the end."""
    ds.writer.close_writer()  # data/chunk-*/file-*.parquet
    ds.meta._close_writer()  # meta/episodes/...: flushes LeRobot's metadata buffer, then closes the file


def episode_files(root: Path) -> list[str]:
    root = Path(root)
    return sorted(
        str(p.relative_to(root)) for d in EPISODE_DIRS if (root / d).exists() for p in (root / d).rglob("*")
        if p.is_file()
    )  # fmt: skip


def write_progress(root: Path, config: dict, episodes: list[dict], attempts: int, complete: bool) -> None:
    """Record the finalised dataset's state (call right after the episode's files are closed)."""
    root = Path(root)
    meta = root / "meta"
    progress = {
        "config": config,
        "complete": complete,
        "attempts": attempts,
        "episodes": episodes,
        "files": episode_files(root),
        "info": json.loads((meta / "info.json").read_text()),
        "stats": json.loads((meta / "stats.json").read_text()) if (meta / "stats.json").is_file() else None,
    }
    tmp = root / (PROGRESS_FILE + ".tmp")
    tmp.write_text(json.dumps(progress, default=str))
    os.replace(tmp, root / PROGRESS_FILE)


def config_changes(recorded: dict, config: dict) -> list[str]:
    """Fields whose value differs from the run that started the dataset (other than the resumable ones)."""
    keys = (set(recorded) | set(config)) - set(RESUMABLE_CHANGES)
    return sorted(
        k for k in keys if json.dumps(recorded.get(k), default=str) != json.dumps(config.get(k), default=str)
    )


def restore_complete_episodes(root: Path, progress: dict) -> list[str]:
    """Make the folder hold exactly the recorded episodes: delete what an interrupted episode wrote (files not
    in the record, staged frames), restore info.json / stats.json. Returns the deleted files."""
    root = Path(root)
    keep = set(progress["files"])
    missing = [f for f in keep if not (root / f).is_file()]
    if missing:
        raise UserError(
            f"{root} lost files of its complete episodes ({missing[0]} ...): it cannot be "
            f"continued; delete it and rerun cqnas-datagen"
        )
    removed = [f for f in episode_files(root) if f not in keep]
    for f in removed:
        (root / f).unlink()
    shutil.rmtree(root / "images", ignore_errors=True)  # frames staged for the interrupted episode's video
    (root / "meta" / "info.json").write_text(json.dumps(progress["info"], indent=4))
    if progress["stats"] is not None:
        (root / "meta" / "stats.json").write_text(json.dumps(progress["stats"], indent=4))
    return removed
