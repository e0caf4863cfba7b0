"""CQN-AS policy for LeRobot. Importing this package registers the `cqnas` policy type."""

from cqnas_lerobot.policy.configuration_cqnas import CQNASConfig
from cqnas_lerobot.policy.modeling_cqnas import CQNASPolicy
from cqnas_lerobot.policy.processor_cqnas import make_cqnas_pre_post_processors

__all__ = ["CQNASConfig", "CQNASPolicy", "make_cqnas_pre_post_processors"]
