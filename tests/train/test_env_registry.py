"""cqnas-train's `--env` is any env of LeRobot's registry (issue 12 item 2): the presets' `env` sections
without `type` stay cqnas_metaworld; LeRobot's own metaworld (480x480 frames, next-step autoreset, its
own final_info), gym-aloha, and a user's plugin found by LeRobot's discovery train offline -> online."""

import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import draccus
import numpy as np
import pytest
from dataset_factory import write_dataset
from lerobot.envs.configs import AlohaEnv, MetaworldEnv

import cqnas_lerobot.policy  # noqa: F401 - registers --policy.type=cqnas
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.datagen.cli import generate
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train.cli import Trainer
from cqnas_lerobot.train.config import CQNASTrainConfig

REPO = Path(__file__).resolve().parents[2]
TINY_POLICY = dict(frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, image_size=32,
                   device="cpu", push_to_hub=False)  # fmt: skip


@pytest.mark.parametrize("preset", sorted((REPO / "policies").glob("*.json")), ids=lambda p: p.stem)
def test_presets_without_env_type_stay_cqnas_metaworld(preset):
    cfg = draccus.parse(CQNASTrainConfig, config_path=str(preset), args=[])
    section = json.loads(preset.read_text())["env"]
    assert cfg.env.type == section.get("type", "cqnas_metaworld")  # no type: the project's env, as before
    assert cfg.env.task == section["task"]
    # the run folder's train_config.json names the type, and reads back (resume)
    stream = io.StringIO()
    with draccus.config_type("json"):
        draccus.dump(cfg, stream)
    encoded = json.loads(stream.getvalue())
    assert encoded["env"]["type"] == cfg.env.type
    back = draccus.decode(CQNASTrainConfig, encoded)
    assert type(back.env) is type(cfg.env) and back.env.task == cfg.env.task


def test_env_type_picks_lerobot_envs():
    cfg = draccus.parse(CQNASTrainConfig, args=["--env.type=metaworld", "--env.task=metaworld-reach-v3"])
    assert type(cfg.env) is MetaworldEnv and cfg.env.task == "metaworld-reach-v3"
    cfg = draccus.parse(CQNASTrainConfig, args=["--env.type=aloha", "--env.task=AlohaTransferCube-v0"])
    assert type(cfg.env) is AlohaEnv
    cfg = draccus.parse(CQNASTrainConfig, args=["--env.task=reach-v3", "--env.obs_type=state"])
    assert type(cfg.env) is CQNASMetaWorldEnvConfig and cfg.env.obs_type == "state"


@pytest.fixture(scope="module")
def lerobot_metaworld_dataset(tmp_path_factory) -> DatasetConfig:
    """cqnas-datagen's LeRobot layout: observation.image (32x32 here) + the 4-dim hand state."""
    dataset = DatasetConfig(repo_id="local/reach_lerobot", root=str(tmp_path_factory.mktemp("lr") / "ds"),
                            camera_keys=["observation.image"], success_from="all")  # fmt: skip
    generate(GenerateConfig(task="reach-v3", num_episodes=1, noise="noisy", lerobot_format=True,
                            image_size=32, max_episode_steps=10, dataset=dataset))  # fmt: skip
    return dataset


def tiny_run(trainer: Trainer) -> dict:
    summary = trainer.run()
    assert summary["updates"] == trainer.cfg.offline_steps + trainer.cfg.online_steps  # utd 1
    assert summary["online_steps"] == trainer.cfg.online_steps
    assert Path(summary["policy_dir"], "model.safetensors").is_file()
    return summary


def test_lerobot_metaworld_env_offline_online(lerobot_metaworld_dataset, tmp_path):
    """LeRobot's own `--env.type=metaworld`: 480x480 frames stored at the dataset's 32x32, its episodes
    capped by --max_episode_steps (it runs 500 otherwise), its next-step autoreset handled."""
    from lerobot.envs.factory import make_env_config

    cfg = CQNASTrainConfig(
        dataset=lerobot_metaworld_dataset, env=make_env_config("metaworld", task="metaworld-reach-v3"),
        policy=CQNASConfig(**TINY_POLICY), output_dir=tmp_path / "run", offline_steps=3, online_steps=4,
        batch_size=8, eval_episodes=1, video_episodes=0, log_freq=1, seed=3, max_episode_steps=3,
    )  # fmt: skip
    trainer = Trainer(cfg)
    summary = tiny_run(trainer)
    assert summary["online_episodes"] == 1  # 4 steps, episodes of 3
    online = trainer.replay.online
    assert online.num_frames == 3
    assert online._images["observation.image"].shape[1:] == (3, 32, 32)  # the env renders 480x480
    frames = online._images["observation.image"][:3]
    assert frames.std() > 5  # a real rendered scene, not a blank frame
    assert np.all(np.abs(online._actions[:3]) <= 1.0)


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("gym_aloha") is None, reason="gym-aloha is not installed"
)
def test_lerobot_aloha_env_offline_online(tmp_path):
    """LeRobot's `--env.type=aloha` (gym-aloha): 14-dim joints, camera `top` at 480x640 stored at the
    dataset's size, dataset actions outside the env's declared [-1, 1] box executed as they are."""
    root = tmp_path / "ds"
    write_dataset(root, [4, 4], state_dim=14, action_dim=14, camera="top", image_hw=(24, 32), fps=50)
    dataset = DatasetConfig(repo_id="test/ds", root=str(root), success_from="all")
    from lerobot.envs.factory import make_env_config

    cfg = CQNASTrainConfig(
        dataset=dataset, env=make_env_config("aloha", task="AlohaTransferCube-v0"),
        policy=CQNASConfig(**TINY_POLICY), output_dir=tmp_path / "run", offline_steps=2, online_steps=3,
        batch_size=8, eval_episodes=1, video_episodes=0, log_freq=1, seed=3, max_episode_steps=2,
        warmup_steps=3,
    )  # fmt: skip
    trainer = Trainer(cfg)
    summary = tiny_run(trainer)
    assert summary["online_episodes"] == 1
    online = trainer.replay.online
    assert online._images["observation.images.top"].shape[1:] == (3, 24, 32)
    assert online._states.shape[1:] == (14,)
    # warm-up actions span the dataset's range (its values reach 100s, far outside the declared box)
    assert np.abs(online._actions[:2]).max() > 1.0


PLUGIN = '''
"""A user's env plugin: its own EnvConfig type, its gym id, found by LeRobot's discovery (lerobot_env_*)."""
from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

gym.register("gym_cqnas_reach/Reach-v0", entry_point="cqnas_lerobot.envs.metaworld_env:MetaWorldEnv",
             kwargs={"task": "reach-v3", "obs_type": "state"})


@EnvConfig.register_subclass("cqnas_reach")
@dataclass
class ReachEnv(EnvConfig):
    task: str = "Reach-v0"
    episode_length: int = 20
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        "action": PolicyFeature(FeatureType.ACTION, (4,)),
        "agent_pos": PolicyFeature(FeatureType.STATE, (39,))})
    features_map: dict[str, str] = field(default_factory=lambda: {
        "action": "action", "agent_pos": "observation.state"})

    @property
    def gym_kwargs(self) -> dict:
        return {"max_episode_steps": self.episode_length}
'''


def test_user_env_plugin_found_by_lerobot_discovery(reach_state_dataset, tmp_path):
    plugins = tmp_path / "site"
    (plugins / "lerobot_env_cqnas_reach").mkdir(parents=True)
    (plugins / "lerobot_env_cqnas_reach" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    (plugins / "lerobot_env_cqnas_reach-0.1.dist-info").mkdir()
    (plugins / "lerobot_env_cqnas_reach-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: lerobot_env_cqnas_reach\nVersion: 0.1\n"
    )
    out, ds = tmp_path / "run", reach_state_dataset
    cmd = [
        sys.executable, "-m", "cqnas_lerobot.train.cli", "--env.type=cqnas_reach", "--env.episode_length=10",
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--policy.type=cqnas",
        *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items() if k != "image_size"],
        f"--output_dir={out}", "--offline_steps=5", "--online_steps=12", "--batch_size=8",
        "--eval_episodes=1", "--video_episodes=0", "--log_freq=5",
    ]  # fmt: skip
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", PYTHONPATH=f"{REPO}{os.pathsep}{plugins}")
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, (done.stdout + done.stderr)[-4000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["online_steps"] == 12 and summary["online_episodes"] == 1  # gym's TimeLimit at 10
    saved = json.loads((out / "train_config.json").read_text())
    assert saved["env"]["type"] == "cqnas_reach"


def test_online_envs_episode_rules_on_the_projects_env():
    """Success ends the episode with reward 1 (lerobot-eval's reading of final_info under same-step
    autoreset), the step cap truncates and resets, and each finished env hands over its last observation."""
    from cqnas_lerobot.envs.lerobot_envs import make_online_envs

    cfg = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=150)
    envs = make_online_envs(cfg, 1, max_episode_steps=120)
    try:
        obs, _ = envs.reset(seed=0)
        rewards, terminated, truncated = [], [False], [False]
        while not (terminated[0] or truncated[0]):
            obs, reward, terminated, truncated, info = envs.step(np.stack(envs.call("expert_action")))
            rewards.append(float(reward[0]))
        assert terminated[0] and info["is_success"][0], len(rewards)  # the scripted expert reaches the goal
        assert rewards == [0.0] * (len(rewards) - 1) + [1.0]  # sparse: 1 on the success step only
        assert info["_final_obs"][0] and info["final_obs"][0]["agent_pos"].shape == (39,)
        assert not np.allclose(info["final_obs"][0]["agent_pos"], obs["agent_pos"][0])  # next episode began
        capped = make_online_envs(cfg, 1, max_episode_steps=5)
        capped.reset(seed=1)
        ends = [capped.step(np.zeros((1, 4), np.float32))[3][0] for _ in range(10)]
        assert ends == [False] * 4 + [True] + [False] * 4 + [True]  # truncated every 5 steps, then reset
        capped.close()
    finally:
        envs.close()


def test_acts_as_under_lerobot_eval_rollout(lerobot_metaworld_dataset, tmp_path):
    """The same policy on the same seed in LeRobot's metaworld env: the actions of cqnas-train's evaluation
    equal those of lerobot-eval's own `rollout()` (same observation conversion, processors, env processors)."""
    import torch
    from lerobot.envs.factory import make_env_config
    from lerobot.scripts.lerobot_eval import rollout

    from cqnas_lerobot.train.evaluate import evaluate

    cfg = CQNASTrainConfig(
        dataset=lerobot_metaworld_dataset, env=make_env_config("metaworld", task="metaworld-reach-v3"),
        policy=CQNASConfig(**TINY_POLICY), output_dir=tmp_path / "run", offline_steps=0, online_steps=0,
        batch_size=8, eval_episodes=1, video_episodes=0, seed=3,
    )  # fmt: skip
    trainer = Trainer(cfg)
    for _ in range(3):  # away from the zero-initialised critic, whose bins all tie
        trainer.update()
    envs, policy = trainer.eval_envs, trainer.policy.eval()
    for env in envs.envs.envs:  # both loops run to the env's _max_episode_steps (500 as shipped)
        env._max_episode_steps = 4
    envs.max_episode_steps = 4
    torch.manual_seed(0)
    theirs = rollout(
        envs.envs, policy, trainer.env_pre, trainer.env_post, trainer.pre, trainer.post, seeds=[7]
    )
    torch.manual_seed(0)
    ours = []
    original = trainer.actor.act
    trainer.actor.act = lambda batch, explore: ours.append(original(batch, explore)) or ours[-1]
    result = evaluate(trainer.actor, envs, 1, seed=7)
    assert result["lengths"] == [4]
    np.testing.assert_array_equal(np.concatenate(ours), theirs["action"][0].numpy())
    assert len({tuple(a) for a in theirs["action"][0].tolist()}) > 1  # the actions follow the frames
    envs.close()
