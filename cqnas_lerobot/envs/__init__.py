"""Simulation layer: Meta-World, and gym-aloha (cqnas_lerobot.envs.aloha_env, imported when used).

The GL backend is chosen here, before metaworld / dm_control import mujoco.
"""

from cqnas_lerobot.envs.rendering import select_gl_backend

select_gl_backend()

from cqnas_lerobot.envs.aloha_config import CQNASAlohaEnvConfig  # noqa: E402
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig  # noqa: E402
from cqnas_lerobot.envs.metaworld_env import TASKS, MetaWorldEnv, resolve_task  # noqa: E402
from cqnas_lerobot.envs.vector import make_vector_env  # noqa: E402

__all__ = [
    "CQNASAlohaEnvConfig",
    "CQNASMetaWorldEnvConfig",
    "MetaWorldEnv",
    "TASKS",
    "make_vector_env",
    "resolve_task",
    "select_gl_backend",
]
