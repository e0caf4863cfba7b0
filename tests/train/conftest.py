import pytest

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.datagen.cli import generate
from cqnas_lerobot.datagen.config import GenerateConfig


@pytest.fixture(scope="session")
def reach_state_dataset(tmp_path_factory) -> DatasetConfig:
    """6 noisy reach-v3 episodes, state only, written by cqnas-datagen (LeRobot's writer)."""
    root = tmp_path_factory.mktemp("datasets") / "reach_state"
    dataset = DatasetConfig(
        repo_id="local/reach_state", root=str(root), camera_keys=[], success_from="column"
    )
    generate(
        GenerateConfig(
            task="reach-v3",
            num_episodes=6,
            noise="noisy",
            obs_type="state",
            max_episode_steps=60,
            dataset=dataset,
        )
    )
    return dataset
