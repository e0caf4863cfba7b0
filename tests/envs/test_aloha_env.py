"""The cheap-render gym-aloha env: LeRobot's aloha layout through LeRobot's own env factory, gym-aloha's
physics and cube placement, and frames that differ from the default render only by lighting."""

import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env
from lerobot.envs.utils import preprocess_observation

from cqnas_lerobot.envs import CQNASAlohaEnvConfig
from cqnas_lerobot.envs.aloha_env import AlohaEnv


def test_lerobot_make_env_gives_aloha_dataset_keys_and_shapes():
    cfg = EnvConfig.get_choice_class("cqnas_aloha")()
    assert isinstance(cfg, CQNASAlohaEnvConfig) and cfg.fps == 50
    envs = make_env(cfg, n_envs=1)[cfg.type][0]
    try:
        obs, _ = envs.reset(seed=[0])
        batch = preprocess_observation(obs)
        assert set(batch) == {"observation.images.top", "observation.state"}
        assert tuple(batch["observation.images.top"].shape) == (1, 3, 84, 84)
        assert tuple(batch["observation.state"].shape) == (1, 14)
        assert envs.single_action_space.shape == (14,)
        _, reward, terminated, truncated, info = envs.step(obs["agent_pos"].astype(np.float32))
        assert reward.tolist() == [0.0] and not terminated[0] and not truncated[0]
        assert info["is_success"].tolist() == [False]
    finally:
        envs.close()
    # the config's features map to the same names (what lerobot-eval and the trainers check against)
    assert set(cfg.features_map.values()) == {"action", "observation.images.top", "observation.state"}


def test_reset_seed_places_the_cube_as_gym_aloha_does_and_physics_match():
    import gym_aloha  # noqa: F401  (registers gym_aloha/*)

    shipped = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos").unwrapped
    ours = AlohaEnv("transfer_cube", image_size=32)
    for seed in (0, 7):
        shipped_obs, _ = shipped.reset(seed=seed)
        ours_obs, _ = ours.reset(seed=seed)
        np.testing.assert_allclose(ours.object_pose(), shipped._env.physics.data.qpos[16:])
        np.testing.assert_allclose(ours_obs["agent_pos"], shipped_obs["agent_pos"], atol=1e-6)
    action = ours_obs["agent_pos"].copy()
    action[[1, 8]] += 0.2  # both shoulders forward, grippers as they are
    for _ in range(3):
        shipped_obs, *_ = shipped.step(action.astype(np.float64))
        ours_obs, *_ = ours.step(action)
    np.testing.assert_allclose(ours_obs["agent_pos"], shipped_obs["agent_pos"], atol=1e-5)
    assert np.abs(ours_obs["agent_pos"][[1, 8]] + 0.96).min() > 0.05  # the arms did move
    ours.close()


def test_cheap_render_differs_from_default_only_by_lighting():
    frames = {}
    for fast in (False, True):
        env = AlohaEnv("transfer_cube", image_size=84, fast_render=fast)
        frames[fast] = env.reset(seed=3)[0]["pixels"]["top"].astype(float)
        env.close()
    cheap, default = frames[True], frames[False]
    for frame in (cheap, default):
        assert frame.shape == (84, 84, 3) and frame.std() > 15  # not blank
    assert np.abs(cheap - default).mean() > 0.5  # the settings did change the render ...
    corr = np.corrcoef(cheap.mean(-1).ravel(), default.mean(-1).ravel())[0, 1]
    assert corr > 0.9, corr  # ... but it is the same scene from the same camera
    other = AlohaEnv("transfer_cube", image_size=84)
    moved = other.reset(seed=11)[0]["pixels"]["top"].astype(float)  # cube elsewhere
    other.close()
    red = lambda f: (f[..., 0] > 120) & (f[..., 1] < 80)  # noqa: E731  the red cube's pixels
    assert red(cheap).sum() > 5 and (red(cheap) != red(moved)).sum() > 5


def test_truncates_at_step_limit_with_sparse_zero_reward():
    env = AlohaEnv("transfer_cube", image_size=16, max_episode_steps=3)
    obs, _ = env.reset(seed=0)
    out = [env.step(obs["agent_pos"]) for _ in range(3)]
    assert [o[1] for o in out] == [0.0] * 3 and [o[3] for o in out] == [False, False, True]
    assert all(o[4]["stage_reward"] == 0 for o in out)
    env.close()


@pytest.mark.parametrize("kwargs", [dict(task="push"), dict(obs_type="state"), dict(camera="nope")])
def test_bad_settings_are_one_line_errors(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        AlohaEnv(**kwargs)
    if "camera" not in kwargs:
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            CQNASAlohaEnvConfig(**kwargs)
