"""The ACT baseline's lerobot-train plugin (experiments/baselines/memory_columns) gives LeRobot's items unchanged."""

import importlib
from pathlib import Path

import pytest
import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ROOT = Path(__file__).resolve().parents[2]
FPS = 10
DELTAS = {  # past and future frames, so windows run over both episode edges and get padded
    "action": [i / FPS for i in range(-1, 5)],
    "observation.state": [-0.2, -0.1, 0.0],
    "next.reward": [0.0, 0.1],
    "observation.images.wrist": [-0.1, 0.0],  # an image column: still read by LeRobot's own query
}


def _items(root: Path, episodes) -> list[dict]:
    ds = LeRobotDataset("test/ds", root=root, episodes=episodes, delta_timestamps=DELTAS)
    return [ds[i] for i in range(len(ds))]


@pytest.mark.parametrize("episodes", [None, [0, 2]], ids=["all", "episodes_0_2"])
def test_items_are_lerobots_own_bit_for_bit(reward_dataset, episodes, monkeypatch):
    """On conftest's 3-episode dataset with a PNG image column and reward columns."""
    monkeypatch.syspath_prepend(str(ROOT))
    plugin = importlib.import_module("experiments.baselines.memory_columns")  # as lerobot-train's loader does
    assert DatasetReader._query_hf_dataset is plugin.query_from_memory  # importing it installs it
    assert plugin.STOCK_QUERY.__module__ == "lerobot.datasets.dataset_reader"
    monkeypatch.setattr(DatasetReader, "_query_hf_dataset", plugin.STOCK_QUERY)
    stock = _items(reward_dataset, episodes)
    monkeypatch.setattr(DatasetReader, "_query_hf_dataset", plugin.query_from_memory)
    held = _items(reward_dataset, episodes)
    assert len(held) == len(stock) == (18 if episodes is None else 15)
    for a, b in zip(stock, held, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            if torch.is_tensor(a[key]):
                assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), key
            else:
                assert a[key] == b[key], key
    assert any(bool(item["action_is_pad"].any()) for item in held)  # the edges were exercised
