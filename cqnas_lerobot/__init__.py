"""cqnas_lerobot: CQN-AS offline-to-online RL on LeRobot datasets.

Importing the package registers the `cqnas` policy config and the `cqnas_metaworld` and `cqnas_aloha` env configs with
LeRobot (lerobot-train / lerobot-eval import it through the `lerobot_policy_cqnas` distribution).
"""

from cqnas_lerobot.envs import CQNASAlohaEnvConfig, CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig

__version__ = "0.1.0"
__all__ = ["CQNASAlohaEnvConfig", "CQNASConfig", "CQNASMetaWorldEnvConfig", "__version__"]
