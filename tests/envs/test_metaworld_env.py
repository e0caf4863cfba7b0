import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import env_to_policy_features, preprocess_observation

from cqnas_lerobot.envs import CQNASMetaWorldEnvConfig, MetaWorldEnv, make_vector_env, resolve_task


def rollout_expert(env, seed, limit):
    env.reset(seed=seed)
    for step in range(1, limit + 1):
        _, reward, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            return step, reward, terminated, info
    raise AssertionError("episode neither terminated nor truncated at its step limit")


@pytest.mark.parametrize("task", ["drawer-open-v3", "push-v3"])
def test_84px_frame_renders_headless_and_is_not_blank(task):
    env = MetaWorldEnv(task, obs_type="pixels_agent_pos")
    obs, _ = env.reset(seed=0)
    frame = obs["pixels"]["corner2"]
    assert frame.shape == (84, 84, 3) and frame.dtype == np.uint8
    assert frame.std() > 20  # a blank or single-colour frame has ~0 spread
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 200
    env.close()


def test_two_tasks_render_different_scenes():
    frames = []
    for task in ["drawer-open-v3", "push-v3"]:
        env = MetaWorldEnv(task)
        frames.append(env.reset(seed=0)[0]["pixels"]["corner2"].astype(int))
        env.close()
    changed = (np.abs(frames[0] - frames[1]).max(axis=-1) > 30).mean()
    assert changed > 0.03, changed  # the drawer vs. the puck: a visible share of the frame differs


@pytest.mark.parametrize("task", ["drawer-open-v3", "push-v3", "pick-place-v3"])
def test_scripted_expert_succeeds_within_limit(task):
    env = MetaWorldEnv(task, obs_type="state", max_episode_steps=200)
    for seed in range(3):
        steps, reward, terminated, info = rollout_expert(env, seed, 200)
        assert terminated and info["is_success"] and reward == 1.0, (task, seed, steps)


def test_sparse_reward_and_truncation_at_step_limit():
    env = MetaWorldEnv("pick-place-v3", obs_type="state", max_episode_steps=7)
    env.reset(seed=0)
    rewards = []
    for _ in range(7):
        _, reward, terminated, truncated, _ = env.step(np.zeros(4))
        rewards.append(reward)
    assert rewards == [0.0] * 7 and not terminated and truncated


def test_reset_seed_reproduces_layout_and_frames():
    env = MetaWorldEnv("pick-place-v3")
    a, _ = env.reset(seed=5)
    env.step(env.action_space.sample())
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
    np.testing.assert_array_equal(a["pixels"]["corner2"], b["pixels"]["corner2"])
    assert not np.allclose(a["agent_pos"], c["agent_pos"])  # the object moved
    other = MetaWorldEnv("pick-place-v3")  # a fresh instance too
    np.testing.assert_array_equal(other.reset(seed=5)[0]["agent_pos"], a["agent_pos"])


def test_bad_task_name_is_one_line_listing_valid_names():
    with pytest.raises(ValueError) as err:
        MetaWorldEnv("drawer-opn")
    message = str(err.value)
    assert "\n" not in message and "drawer-open-v3" in message and "pick-place-v3" in message
    assert resolve_task("metaworld-push-v3") == resolve_task("push") == "push-v3"


def test_hand_state_and_corner2_match_lerobots_own_metaworld_env():
    from lerobot.envs.metaworld import MetaworldEnv

    ours = MetaWorldEnv("drawer-open-v3", state_type="hand", image_size=480, fast_render=False)
    theirs = MetaworldEnv(task="metaworld-drawer-open-v3", obs_type="pixels_agent_pos")
    a, _ = ours.reset(seed=3)
    b, _ = theirs.reset(seed=3)
    np.testing.assert_allclose(a["agent_pos"], b["agent_pos"], atol=1e-6)
    np.testing.assert_array_equal(a["pixels"]["corner2"], b["pixels"])
    ours.close()
    theirs.close()


@pytest.mark.parametrize("use_async", [False, True])
def test_vector_env_steps_in_parallel_and_autoresets(use_async):
    envs = make_vector_env(2, use_async=use_async, task="reach-v3", obs_type="state", max_episode_steps=5)
    obs, _ = envs.reset(seed=0)
    assert obs["agent_pos"].shape == (2, 39)
    assert not np.allclose(obs["agent_pos"][0], obs["agent_pos"][1])  # seeds 0 and 1
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(np.zeros((2, 4), np.float32))
    assert truncated.all() and "final_obs" in info
    assert envs.call("task_description")[0] == MetaWorldEnv("reach-v3").task_description
    envs.close()


def test_env_config_is_registered_and_maps_to_lerobot_keys():
    cfg = EnvConfig.get_choice_class("cqnas_metaworld")(task="metaworld-drawer-open-v3")
    assert isinstance(cfg, CQNASMetaWorldEnvConfig) and cfg.task == "drawer-open-v3"
    features = env_to_policy_features(cfg)
    assert features["observation.state"].shape == (39,)
    assert features["observation.images.corner2"].shape == (3, 84, 84)
    vec = cfg.create_envs(n_envs=1)["cqnas_metaworld"][0]
    obs, _ = vec.reset(seed=0)
    batch = preprocess_observation(obs)
    assert set(batch) == {"observation.state", "observation.images.corner2"}
    assert batch["observation.images.corner2"].shape == (1, 3, 84, 84)
    vec.close()


def test_lerobots_own_metaworld_env_config_still_works():
    from lerobot.envs.configs import MetaworldEnv as MetaworldEnvConfig

    cfg = MetaworldEnvConfig(task="metaworld-reach-v3")
    vec = cfg.create_envs(n_envs=1)["metaworld-reach-v3"][0]
    obs, _ = vec.reset(seed=0)
    assert obs["pixels"].shape == (1, 480, 480, 3) and obs["agent_pos"].shape == (1, 4)
    vec.close()
    assert isinstance(gym.vector.SyncVectorEnv, type)
