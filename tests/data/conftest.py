"""Session datasets for the data-layer tests (see dataset_factory.py)."""

from pathlib import Path

import pytest
from dataset_factory import write_dataset


@pytest.fixture(scope="session")
def wrist_video_dataset(tmp_path_factory) -> Path:
    """Own-dataset shape: camera 'wrist' (video), 7-dim state, no reward columns."""
    return write_dataset(tmp_path_factory.mktemp("wrist") / "ds", [6, 2, 9, 5])


@pytest.fixture(scope="session")
def reward_dataset(tmp_path_factory) -> Path:
    """Camera 'wrist' as PNG images, with next.reward/next.success, episodes 0 and 2 successful."""
    return write_dataset(
        tmp_path_factory.mktemp("rew") / "ds",
        [7, 3, 8],
        rewards=True,
        success_episodes=(0, 2),
        use_videos=False,
    )
