"""cqnas-datagen end to end on tiny runs: LeRobot-loadable output, SIGINT safety, clear errors."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import load_dataset
from cqnas_lerobot.datagen.cli import main

REPO = Path(__file__).resolve().parents[2]
LOAD_SNIPPET = (
    "import sys; from lerobot.datasets.lerobot_dataset import LeRobotDataset; "
    "d = LeRobotDataset('local/t', root=sys.argv[1]); it = d[len(d) - 1]; "
    "print('EPISODES', d.num_episodes, 'FRAMES', d.num_frames, sorted(d.meta.features))"
)


def load_in_fresh_process(root: Path) -> str:
    out = subprocess.run(
        [sys.executable, "-c", LOAD_SNIPPET, str(root)], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_pixels_lerobot_format_in_process(tmp_path):
    root = tmp_path / "ds"
    rc = main(
        [
            "--config_path=datasets_cfg/metaworld_lerobot.yaml",
            "--num_episodes=2",
            "--image_size=32",
            "--max_episode_steps=12",
            "--use_videos=false",
            f"--dataset.root={root}",
            "--dataset.repo_id=local/t",
        ]
    )
    assert rc == 0
    cfg = DatasetConfig.from_file(
        REPO / "datasets_cfg/metaworld_lerobot.yaml", root=str(root), repo_id="local/t", require_demos=False
    )
    data = load_dataset(cfg)
    assert data.states.shape == (24, 4)  # LeRobot's agent_pos
    assert data.images["observation.image"].shape == (24, 3, 32, 32)
    assert data.fps == 80 and not data.episode_success.any()  # 12 steps never open the drawer
    assert data.actions.min() >= -1 and data.actions.max() <= 1
    # the output root must not exist
    assert main(["--num_episodes=1", "--obs_type=state", f"--dataset.root={root}"]) == 1


def test_sigint_leaves_a_loadable_dataset(tmp_path):
    root = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "cqnas_lerobot.datagen.cli",
        "--obs_type=state",
        "--noise=noisy",
        "--num_episodes=200",
        "--max_episode_steps=60",
        "--dataset.repo_id=local/t",
        f"--dataset.root={root}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    seen = []
    reader = threading.Thread(target=lambda: seen.extend(iter(lambda: proc.stdout.read(64), "")), daemon=True)
    reader.start()
    deadline = time.time() + 120
    while time.time() < deadline and not re.search(r"\b[2-9]/200\b", "".join(seen)):
        time.sleep(0.2)
    assert proc.poll() is None, "".join(seen)[-2000:]
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=120)
    reader.join(timeout=5)
    log = "".join(seen)
    assert rc == 130, log[-2000:]
    assert "stopped by SIGINT" in log
    out = load_in_fresh_process(root)
    n_eps = int(re.search(r"EPISODES (\d+)", out).group(1))
    assert 2 <= n_eps < 200
    assert "next.success" in out and "observation.state" in out
    data = load_dataset(DatasetConfig(repo_id="local/t", root=str(root), camera_keys=[], require_demos=False))
    assert len(data.episode_lengths) == n_eps and np.all(data.episode_lengths <= 60)
