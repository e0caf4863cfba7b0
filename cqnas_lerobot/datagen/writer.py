"""The one dataset writer of cqnas-datagen: an episode source (metaworld.py, aloha.py) makes episode i from
its seed; this module does everything else, for every suite.

It creates the LeRobot v3 dataset with LeRobot's own writer, or continues one a killed run left (resume.py),
holds the run lock beside the dataset folder, rolls episodes out (seed + attempt) under a tqdm bar, keeps or
drops failed ones, records progress after each kept episode, and finalises. Ctrl-C / SIGTERM: the current
episode is discarded, the finished ones are finalised into a valid dataset. Killed (kill -9, power loss):
the complete episodes stay readable and the same command continues from the next episode; so does a rerun
with a larger num_episodes on a finished dataset.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from collections.abc import Callable, Generator
from dataclasses import asdict
from pathlib import Path
from typing import Protocol

import numpy as np

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.data.partial import UNFINISHED_FIX
from cqnas_lerobot.datagen import resume
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.run_lock import FolderLock

# One episode: yields its frames (LeRobot `add_frame` dicts), returns its record ("success", "length",
# "jerk", and whatever else the suite reports per episode).
Episode = Generator[dict, None, dict]


class EpisodeSource(Protocol):
    """What a suite supplies: the dataset's layout and, per seed, one deterministic episode."""

    task: str  # resolved task name
    fps: int
    features: dict  # LeRobot feature spec

    def episode(self, seed: int) -> Episode: ...

    def summarize(self, episodes: list[dict]) -> dict:
        """Suite-specific fields of the run summary (from the per-episode records)."""
        ...

    def close(self) -> None: ...


class StopFlag:
    """SIGINT/SIGTERM set a flag; the writer checks it between steps."""

    def __init__(self):
        self.signum: int | None = None
        self._previous = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, _frame):
        if self.signum is not None:  # second signal: the user insists
            raise KeyboardInterrupt
        self.signum = signum
        print(
            f"\n{signal.Signals(signum).name}: finishing up (the current episode is discarded) ...",
            file=sys.stderr,
        )

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


def output_root(cfg: GenerateConfig) -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(cfg.dataset.root) if cfg.dataset.root else HF_LEROBOT_HOME / cfg.dataset.repo_id


def write_dataset(cfg: GenerateConfig, make_source: Callable[[GenerateConfig], EpisodeSource]) -> dict:
    """Write (or continue) the dataset; returns the summary dict (also printed). One writer per dataset
    folder: the lock sits beside it (LeRobot creates the folder itself), and a second cqnas-datagen is
    refused naming it. `make_source` is called once the output folder was accepted."""
    root = output_root(cfg)
    with FolderLock(root, "cqnas-datagen", "--dataset.root", beside=True):
        config = asdict(cfg)
        progress = resume.progress_to_continue(root, config)
        source = make_source(cfg)
        try:
            return _write(cfg, source, root, config, progress)
        finally:
            source.close()


def _open_dataset(cfg: GenerateConfig, source: EpisodeSource, root: Path, progress: dict | None):
    """The LeRobot dataset to add episodes to, the kept episodes' records and the attempts made so far."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if progress is None:
        ds = LeRobotDataset.create(
            cfg.dataset.repo_id,
            fps=source.fps,
            features=source.features,
            root=root,
            robot_type=cfg.robot_type,
            use_videos=cfg.use_videos,
        )
        return ds, [], 0
    removed = resume.restore_complete_episodes(root, progress)
    ds = LeRobotDataset.resume(cfg.dataset.repo_id, root=root)
    episodes, attempts = list(progress["episodes"]), progress["attempts"]
    print(
        f"cqnas-datagen: continuing {root}: {len(episodes)} of {cfg.num_episodes} episodes complete"
        + (f" (removed {len(removed)} files of the interrupted episode)" if removed else "")
        + f", next seed {cfg.seed + attempts}",
        flush=True,
    )
    return ds, episodes, attempts


def add_episode(ds, episode: Episode, stop: StopFlag) -> dict | None:
    """Feed the episode's frames to `ds`; its record, or None when a signal stopped it halfway."""
    while stop.signum is None:
        try:
            frame = next(episode)
        except StopIteration as end:
            return end.value
        ds.add_frame(frame)
    episode.close()
    return None


def _write(
    cfg: GenerateConfig, source: EpisodeSource, root: Path, config: dict, progress: dict | None
) -> dict:
    from tqdm import tqdm

    ds, episodes, attempts = _open_dataset(cfg, source, root, progress)
    max_attempts = cfg.attempt_limit
    chunk_settings = resume.lerobot_file_sizes(ds.meta.get_chunk_settings())  # not the limit set below
    resume.one_file_per_episode(ds)
    t0 = time.time()
    with StopFlag() as stop:
        bar = tqdm(total=cfg.num_episodes, initial=len(episodes), desc=f"{source.task} [{cfg.noise}]", unit="ep",
                   dynamic_ncols=True)  # fmt: skip
        try:
            while len(episodes) < cfg.num_episodes and attempts < max_attempts and stop.signum is None:
                seed = cfg.seed + attempts
                record = add_episode(ds, source.episode(seed), stop)
                if record is None:  # not counted as an attempt: a rerun makes this seed's episode again
                    break
                attempts += 1
                if not record["success"] and not cfg.keep_failed:
                    ds.clear_episode_buffer()
                    continue
                ds.save_episode()
                episodes.append({"seed": seed, **record})
                resume.close_episode_files(ds)  # complete on disk now, so a kill -9 keeps it
                resume.record_file_sizes(root, chunk_settings)
                resume.write_progress(root, config, episodes, attempts, complete=False)
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.2f}")
        finally:
            bar.close()
            interrupted = stop.signum
            if ds.has_pending_frames():
                ds.clear_episode_buffer()
            done = (len(episodes) >= cfg.num_episodes or attempts >= max_attempts) and not interrupted
            if sys.exc_info()[0] is None:  # finished or stopped: LeRobot's file sizes for later writers
                ds.meta.update_chunk_settings(**chunk_settings)
            ds.finalize()
            if episodes and sys.exc_info()[0] is None:
                resume.write_progress(root, config, episodes, attempts, complete=done)

    if not episodes:
        shutil.rmtree(root, ignore_errors=True)
        raise UserError(_nothing_written(cfg, root, interrupted, attempts))
    summary = _summary(cfg, source, root, episodes, attempts, interrupted, time.time() - t0)
    if cfg.summary_path:
        Path(cfg.summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(cfg.summary_path).write_text(json.dumps({**summary, "config": config}, indent=2, default=str))
    return summary


def _nothing_written(cfg: GenerateConfig, root: Path, interrupted: int | None, attempts: int) -> str:
    if interrupted:
        return (
            f"{signal.Signals(interrupted).name} before the first episode was finished; removed the empty "
            f"--dataset.root={root}: rerun cqnas-datagen to generate it"
        )
    return (
        f"none of the {attempts} episodes succeeded and keep_failed=false; removed the empty "
        f"--dataset.root={root}: raise --max_attempts (now {cfg.attempt_limit}) or pass --keep_failed=true"
    )


def _summary(cfg, source, root, episodes, attempts, interrupted, seconds) -> dict:
    summary = {
        "task": source.task,
        "suite": cfg.suite,
        "noise": cfg.noise,
        "noise_scale": cfg.noise_scale,
        "root": str(root),
        "episodes": len(episodes),
        "attempts": attempts,
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "mean_length": float(np.mean([e["length"] for e in episodes])),
        "mean_jerk": float(np.mean([e["jerk"] for e in episodes])),
        **source.summarize(episodes),
        "seconds": round(seconds, 1),
        "interrupted": signal.Signals(interrupted).name if interrupted else None,
        "per_episode": episodes,
    }
    print(
        f"wrote {len(episodes)} episodes to {root}: success {summary['success_rate']:.2f}, "
        f"mean length {summary['mean_length']:.1f}, jerk {summary['mean_jerk']:.3f}, {summary['seconds']} s"
        + (
            f" (stopped by {summary['interrupted']} after {len(episodes)} of {cfg.num_episodes} episodes: "
            f"{UNFINISHED_FIX})"
            if interrupted
            else ""
        )
    )
    return summary
