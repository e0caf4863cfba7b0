"""Dataset specs, loading through the project's loader, the per-episode table and the preset summary."""

import numpy as np
import pandas as pd
import pytest
from analysis_factory import make_data
from dataset_factory import write_dataset

from cqnas_lerobot.analysis.episodes import (
    dataset_config,
    dataset_configs,
    episode_slices,
    episode_table,
    load_datasets,
    preset_summary,
)
from cqnas_lerobot.analysis.signals import action_jerk, high_frequency_energy, noise_std


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Two LeRobot datasets: with state + camera + reward columns, and one without a state."""
    base = tmp_path_factory.mktemp("episodes")
    full = write_dataset(base / "full", [5, 7, 4], rewards=True, success_episodes=(1,))
    no_state = write_dataset(base / "no_state", [4, 4], state_dim=None, camera="front")
    return full, no_state


def test_dataset_config_sources(written, tmp_path):
    full, no_state = written
    cfg = dataset_config(str(full))
    assert (cfg.root, cfg.repo_id, cfg.camera_keys, cfg.state_key) == (
        str(full),
        "local/full",
        None,
        "observation.state",
    )
    assert not cfg.require_demos and cfg.success_from == "auto"
    assert dataset_config(str(no_state), name="x").state_key is None
    assert dataset_config(str(no_state), name="x").repo_id == "local/x"
    hub = dataset_config("lerobot/some_dataset")
    assert (hub.repo_id, hub.root) == ("lerobot/some_dataset", None)
    preset = dataset_config("datasets_cfg/metaworld_noisy.yaml")
    assert preset.repo_id == "local/metaworld_drawer-open_noisy" and preset.camera_keys == ["corner2"]
    assert not preset.require_demos
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        dataset_config(str(tmp_path))


def test_dataset_configs_spec(written):
    full, no_state = written
    cfgs = dataset_configs(f" a={full}, {no_state} ,")
    assert list(cfgs) == ["a", "no_state"]
    assert cfgs["a"].root == str(full) and cfgs["no_state"].root == str(no_state)
    with pytest.raises(ValueError, match="twice"):
        dataset_configs(f"a={full},a={no_state}")
    with pytest.raises(ValueError, match="no dataset"):
        dataset_configs(" , ")


def test_load_datasets_uses_the_project_loader(written):
    full, no_state = written
    data = load_datasets(f"full={full},bare={no_state}")
    assert data["full"].episode_lengths.tolist() == [5, 7, 4]
    assert data["full"].episode_success.tolist() == [False, True, False]  # from next.success
    assert list(data["full"].images) == ["observation.images.wrist"]
    assert data["bare"].states is None and data["bare"].episode_success.tolist() == [True, True]  # "all"
    table = episode_table(data["full"])
    assert table["return"].tolist() == [0.0, 1.0, 0.0]  # sparse label on the successful episode


def test_episode_table_matches_per_episode_references():
    lengths = [6, 9, 3, 2]
    rng = np.random.default_rng(0)
    rewards = rng.uniform(0, 1, sum(lengths))
    data = make_data(lengths, rewards=rewards, success=[True, False, True, False])
    # a large offset per episode: a measure that crosses an episode boundary would see it
    data.actions += np.repeat(np.arange(len(lengths)) * 50.0, lengths)[:, None].astype(np.float32)
    table = episode_table(data, gamma=0.9)
    assert list(table.columns) == ["episode", "length", "success", "return", "discounted_return", "jerk",
                                   "hf_energy", "noise_std"]  # fmt: skip
    assert table["episode"].tolist() == [10, 11, 12, 13] and table["length"].tolist() == lengths
    assert table["success"].tolist() == [True, False, True, False]
    start = 0
    for i, n in enumerate(lengths):
        a, r = data.actions[start : start + n], rewards[start : start + n]
        row = table.iloc[i]
        assert row["return"] == pytest.approx(r.sum(), rel=1e-6)
        assert row["discounted_return"] == pytest.approx(sum(0.9**j * r[j] for j in range(n)), rel=1e-6)
        assert row["jerk"] == pytest.approx(action_jerk(a))
        assert row["hf_energy"] == pytest.approx(high_frequency_energy(a))
        assert row["noise_std"] == pytest.approx(noise_std(a))
        start += n
    assert table["jerk"].max() < 10  # no 50-unit jump inside any episode
    assert table.loc[3, ["jerk", "noise_std", "hf_energy"]].tolist() == [0.0, 0.0, 0.0]  # 2 steps
    assert [s.stop - s.start for s in episode_slices(data)] == lengths


def test_preset_summary():
    a = pd.DataFrame({"length": [2, 4], "success": [True, False], "jerk": [1.0, 3.0]})
    b = pd.DataFrame({"length": [5, 5, 8], "success": [True, True, True], "jerk": [0.0, 0.0, 0.3]})
    s = preset_summary({"a": a, "b": b}, metrics=["length", "success", "jerk"])
    assert s.index.tolist() == ["a", "b"] and s["episodes"].tolist() == [2, 3]
    assert s.loc["a", "success_mean"] == 0.5 and s.loc["b", "success_mean"] == 1.0
    assert s.loc["a", "length_std"] == pytest.approx(1.0)  # population std
    assert s.loc["b", "jerk_mean"] == pytest.approx(0.1)
