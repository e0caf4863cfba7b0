"""A killed cqnas-datagen keeps its complete episodes, and rerunning it with the same arguments continues to the
same dataset an uninterrupted run writes; an unfinished folder gets a message that says what to do."""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import DatasetValidationError, load_dataset
from cqnas_lerobot.datagen.cli import generate
from cqnas_lerobot.datagen.config import GenerateConfig

ARGS = dict(task="reach-v3", noise="noisy", obs_type="state", max_episode_steps=40, seed=7)
# 3 short transfer-cube episodes (the scripted expert still plans its full 400 steps in the end-effector sim)
ALOHA_ARGS = dict(suite="aloha", task="transfer_cube", cameras="[top]", image_size=16, use_videos="false",
                  noise="noisy", max_episode_steps=30, seed=3, robot_type="aloha")  # fmt: skip
PROGRESS_FILE = "meta/cqnas_datagen_progress.json"  # what cqnas-datagen records after each episode
ENV = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", MUJOCO_GL="egl")
TIMEOUT = 600  # s, per subprocess: a bound only (on a loaded 2-core machine one import takes ~1-2 min)


def cli_args(root: Path, num_episodes: int, args: dict = ARGS) -> list[str]:
    return [*(f"--{k}={v}" for k, v in args.items()), f"--num_episodes={num_episodes}",
            "--dataset.repo_id=local/resume", f"--dataset.root={root}"]  # fmt: skip


def datagen(args: list[str], **popen):
    cmd = [sys.executable, "-m", "cqnas_lerobot.datagen.cli", *args]
    return subprocess.Popen(
        cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen
    )


def recorded_episodes(root: Path) -> int:
    try:
        return len(json.loads((root / PROGRESS_FILE).read_text())["episodes"])
    except (FileNotFoundError, json.JSONDecodeError):
        return 0


def kill_9_after(root: Path, args: list[str], episodes: int, timeout: float = TIMEOUT) -> int:
    """Start cqnas-datagen, SIGKILL it once its progress record holds `episodes`; the episodes kept."""
    proc = datagen(args)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and recorded_episodes(root) < episodes:
        time.sleep(0.05)
    assert proc.poll() is None, proc.stdout.read()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return recorded_episodes(root)


def frames(root: Path, keys=("action", "observation.state", "episode_index", "index")) -> dict:
    ds = LeRobotDataset("local/resume", root=root)
    table = ds.hf_dataset.with_format("numpy")
    return {k: np.asarray(table[k]) for k in keys}


def assert_same_frames(resumed: Path, whole: Path, keys=None) -> None:
    whole_frames = frames(whole) if keys is None else frames(whole, keys)
    resumed_frames = frames(resumed) if keys is None else frames(resumed, keys)
    for key, expected in whole_frames.items():
        np.testing.assert_array_equal(resumed_frames[key], expected, err_msg=key)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("whole") / "ds"
    generate(
        GenerateConfig(num_episodes=6, dataset=DatasetConfig(repo_id="local/resume", root=str(root)), **ARGS)
    )
    return root


def test_kill_9_then_rerun_continues_to_the_same_dataset(uninterrupted, tmp_path, caplog):
    root = tmp_path / "ds"
    kept = kill_9_after(root, cli_args(root, 6), episodes=2)
    assert 2 <= kept < 6

    # what the kill left is a readable dataset of the complete episodes (the loader warns that it is not
    # finished), or, killed while LeRobot wrote an episode, a one-line message that says what to do
    dataset = DatasetConfig(repo_id="local/resume", root=str(root), camera_keys=[], success_from="column")
    try:
        with caplog.at_level("WARNING"):
            data = load_dataset(dataset)
        assert len(data.episode_lengths) >= kept
        assert "rerun cqnas-datagen with the same arguments to finish it" in caplog.text
    except DatasetValidationError as err:
        assert "unfinished cqnas-datagen dataset: rerun cqnas-datagen with the same arguments" in str(err)

    rerun = datagen(cli_args(root, 6))
    output, _ = rerun.communicate(timeout=TIMEOUT)
    assert rerun.returncode == 0, output
    assert f"continuing {root}: " in output and "of 6 episodes complete" in output
    assert_same_frames(root, uninterrupted)

    # a finished dataset is not touched again
    again = subprocess.run([sys.executable, "-m", "cqnas_lerobot.datagen.cli", *cli_args(root, 6)], env=ENV,
                           capture_output=True, text=True, timeout=TIMEOUT)  # fmt: skip
    assert again.returncode == 1
    assert "is already a finished dataset of 6 episodes" in again.stderr.splitlines()[-1]


def test_kill_after_an_episode_was_written_but_not_recorded(uninterrupted, tmp_path):
    """The moment between LeRobot writing an episode's files and the progress record: the rerun drops that
    episode's files and writes it again."""
    root = tmp_path / "ds"
    config = dict(dataset=DatasetConfig(repo_id="local/resume", root=str(root)), **ARGS)
    generate(GenerateConfig(num_episodes=4, **config))
    record = (root / PROGRESS_FILE).read_text()
    generate(GenerateConfig(num_episodes=5, **config))
    (root / PROGRESS_FILE).write_text(record)  # as if killed right after episode 5's files were written
    generate(GenerateConfig(num_episodes=6, **config))
    assert_same_frames(root, uninterrupted)


def test_unfinalised_lerobot_folder_says_what_to_do(tmp_path):
    """A LeRobot writer killed before finalize() (no per-episode closing, no progress record)."""
    root = tmp_path / "unfinished"
    script = textwrap.dedent(f"""
        import os
        import numpy as np
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        features = {{"action": {{"dtype": "float32", "shape": (4,), "names": None}},
                     "observation.state": {{"dtype": "float32", "shape": (3,), "names": None}}}}
        ds = LeRobotDataset.create("local/unfinished", fps=10, features=features, root="{root}", use_videos=False)
        for episode in range(2):
            for _ in range(5):
                ds.add_frame({{"action": np.zeros(4, np.float32), "observation.state": np.zeros(3, np.float32),
                              "task": "t"}})
            ds.save_episode()
        os.kill(os.getpid(), 9)
    """)
    subprocess.run([sys.executable, "-c", script], env=ENV, timeout=TIMEOUT)
    assert (root / "meta" / "info.json").is_file()
    with pytest.raises(DatasetValidationError) as err:
        load_dataset(DatasetConfig(repo_id="local/unfinished", root=str(root), camera_keys=[]))
    message = str(err.value)
    assert "unfinished LeRobot v3 dataset" in message and "write it again into a new root" in message
    assert "hub" not in message and "offline" not in message.lower()
    # cqnas-datagen refuses to write into it (it has no progress record to continue from), in one line
    refused = subprocess.run([sys.executable, "-m", "cqnas_lerobot.datagen.cli", *cli_args(root, 2)], env=ENV,
                             capture_output=True, text=True, timeout=TIMEOUT)  # fmt: skip
    assert refused.returncode == 1 and "is not a dataset cqnas-datagen can continue" in refused.stderr
    assert (root / "meta" / "info.json").is_file()  # nothing deleted
    shutil.rmtree(root)


def test_aloha_kill_9_then_rerun_continues_to_the_same_dataset(tmp_path):
    """The same writer serves gym-aloha: killed after a complete episode, the rerun continues to the dataset
    an uninterrupted run writes, frame for frame (images included)."""
    whole = tmp_path / "whole"
    assert subprocess.run([sys.executable, "-m", "cqnas_lerobot.datagen.cli", *cli_args(whole, 3, ALOHA_ARGS)],
                          env=ENV, capture_output=True, text=True, timeout=TIMEOUT).returncode == 0  # fmt: skip
    root = tmp_path / "ds"
    kept = kill_9_after(root, cli_args(root, 3, ALOHA_ARGS), episodes=1)
    assert 1 <= kept < 3
    rerun = datagen(cli_args(root, 3, ALOHA_ARGS))
    output, _ = rerun.communicate(timeout=TIMEOUT)
    assert rerun.returncode == 0, output
    assert f"continuing {root}: {kept} of 3 episodes complete" in output
    keys = ("action", "observation.state", "observation.images.top", "next.success", "episode_index", "index")
    assert_same_frames(root, whole, keys)
    assert LeRobotDataset("local/resume", root=root).num_episodes == 3
