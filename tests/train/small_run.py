"""The tiny reach-v3 state run the resume and checkpoint tests share: 6 offline updates + 20 env steps of 15-step
episodes, a checkpoint every 5 updates (the newest two kept: 0000021_0000015, 0000026_0000020)."""

from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train.config import CQNASTrainConfig

TINY_POLICY = dict(
    frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False
)
RUN_FLAGS = dict(
    offline_steps=6, online_steps=20, batch_size=8, eval_episodes=1, video_episodes=0, save_freq=5,
    log_freq=1000,  # more than the run's updates: the last update of each phase is still logged
    seed=5,
)  # fmt: skip


def small_config(dataset, out, **overrides) -> CQNASTrainConfig:
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=15)
    kwargs = dict(dataset=dataset, env=env, policy=CQNASConfig(**TINY_POLICY), output_dir=out, **RUN_FLAGS)
    return CQNASTrainConfig(**{**kwargs, **overrides})
