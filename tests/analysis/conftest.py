"""The analysis tests' fixtures: a small saved CQN-AS policy (analysis_factory.py), and the inputs of the
notebook test (a tiny generated dataset per preset and a tiny cqnas-train run)."""

from pathlib import Path

import pytest
from analysis_factory import save_policy


@pytest.fixture(scope="session")
def policy_dir(tmp_path_factory) -> Path:
    return save_policy(tmp_path_factory.mktemp("policy") / "policy")


@pytest.fixture(scope="session")
def notebook_inputs(tmp_path_factory) -> dict:
    """3 episodes per preset (noisy with the 84x84 corner2 camera, the others state only, which is much
    faster) and one tiny state run on the clean dataset, through cqnas_lerobot.analysis.inputs."""
    from cqnas_lerobot.analysis.inputs import make_datasets, make_runs

    out = tmp_path_factory.mktemp("nb")
    roots = make_datasets(
        out, episodes=3, max_steps=100, cameras=("corner2",), state_only=("clean", "very_noisy")
    )
    runs = make_runs(out, roots["clean"], seeds=[0], offline_steps=20, online_steps=60, eval_freq=30,
                     eval_episodes=1, episode_length=40, hidden_dim=32, batch_size=16)  # fmt: skip
    return {"out": out, "datasets": roots, "runs": runs}
