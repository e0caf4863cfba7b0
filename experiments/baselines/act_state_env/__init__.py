"""LeRobot plugin for state-only ACT under lerobot-eval: `--env.type=cqnas_metaworld_envstate`.

LeRobot's ACT needs an image or `observation.environment_state` (ACTConfig.validate_features) and, through
a `batch[OBS_STATE].device` in ACT.forward, also `observation.state`. A state-only ACT is therefore trained
on the state dataset plus a copy of the 39-dim state as `observation.environment_state`
(experiments.common.act_dataset), and evaluated on this env: `--env.type=cqnas_metaworld` (the project's
env, unchanged) whose env processor copies `observation.state` into `observation.environment_state`.

    PYTHONPATH=. lerobot-eval --env.discover_packages_path=experiments.baselines.act_state_env \
        --env.type=cqnas_metaworld_envstate --env.task=push-v3 --env.obs_type=state --policy.path=<act>
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.pipeline import ObservationProcessorStep, ProcessorStepRegistry
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig


@ProcessorStepRegistry.register(name="copy_state_to_environment_state")
@dataclass
class CopyStateToEnvState(ObservationProcessorStep):
    """observation.environment_state = observation.state (both kept)."""

    def observation(self, observation):
        if OBS_STATE in observation:
            observation[OBS_ENV_STATE] = observation[OBS_STATE]
        return observation

    def transform_features(self, features):
        return features


@EnvConfig.register_subclass("cqnas_metaworld_envstate")
@dataclass
class CQNASMetaWorldEnvStateConfig(CQNASMetaWorldEnvConfig):
    """The project's Meta-World env; the policy also sees the state as observation.environment_state."""

    obs_type: str = "state"

    def __post_init__(self):
        super().__post_init__()
        if "agent_pos" in self.features:
            self.features["environment_state"] = PolicyFeature(
                type=FeatureType.ENV, shape=self.features["agent_pos"].shape
            )
            self.features_map["environment_state"] = OBS_ENV_STATE

    def get_env_processors(self):
        return PolicyProcessorPipeline(steps=[CopyStateToEnvState()]), PolicyProcessorPipeline(steps=[])
