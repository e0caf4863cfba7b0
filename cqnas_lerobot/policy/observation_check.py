"""The observation an env gives, checked against what the policy was trained on, before it is normalised.

Under lerobot-eval an env whose state size differs from the policy's (a 4-dim hand state against a 39-dim
policy) otherwise fails inside LeRobot's normaliser with "The size of tensor a (4) must match the size of
tensor b (39)", naming neither the key nor the flag, after lerobot-eval has made its videos folder;
cqnas-train refuses the same mismatch before training (preflight.py). `CheckObservationShapesStep` is the
same check as a preprocessor step (placed before the normaliser), so every tool that runs the policy gets it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry

from cqnas_lerobot.batch_layout import OBS_STATE, is_image_key

STATE_SIZES = {"full": 39, "hand": 4}  # = envs.metaworld_env.STATE_TYPES (not imported: it loads Meta-World)


class ObservationMismatchError(ValueError):
    """The env's observation does not fit the policy; the message names the key, both shapes and the fix."""


def _state_hint(want: tuple) -> str:
    match = [name for name, dim in STATE_SIZES.items() if (dim,) == tuple(want)]
    on = f"--env.state_type={match[0]}" if match else "an env whose state has this size"
    return f"with --env.type=cqnas_metaworld pass {on} (full: 39, hand: 4)"


def check_observation_shapes(input_features: dict[str, PolicyFeature], observation: dict) -> None:
    """Every input the policy reads is in `observation` (batched: [B, ...]) with the trained shape (cameras:
    3 channels; their size is resized by the preprocessor). Raises ObservationMismatchError, one line."""
    for key, feature in input_features.items():
        want = tuple(feature.shape)
        if key not in observation:
            given = ", ".join(sorted(k for k in observation if k.startswith("observation."))) or "nothing"
            raise ObservationMismatchError(
                f"the policy reads {key} {want}, which the env's observation lacks (it gives {given}): evaluate "
                f"in the env the policy was trained in (its --env.obs_type / cameras)"
            )
        # the trailing dims: [B, D] from an env, [B, T, D] from cqnas-train's replay (T stacked frames)
        have = tuple(observation[key].shape[-len(want) :])
        same = have[:1] == want[:1] if is_image_key(key) else have == want
        if not same:
            hint = _state_hint(want) if key == OBS_STATE else "use the env (and camera) it was trained on"
            raise ObservationMismatchError(
                f"{key}: the policy was trained on shape {want}, the env gives {have}: evaluate in the env the "
                f"policy was trained in ({hint})"
            )


@ProcessorStepRegistry.register("cqnas_check_observation_shapes")
@dataclass
class CheckObservationShapesStep(ObservationProcessorStep):
    """Refuse, in one line, an observation whose keys or shapes differ from the policy's input features."""

    features: dict[str, PolicyFeature] = field(default_factory=dict)

    def observation(self, observation: dict) -> dict:
        check_observation_shapes(self.features, observation)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {
            "features": {k: {"type": f.type.value, "shape": list(f.shape)} for k, f in self.features.items()}
        }

    def __post_init__(self):
        from lerobot.configs.types import FeatureType

        self.features = {
            k: f if isinstance(f, PolicyFeature) else PolicyFeature(FeatureType(f["type"]), tuple(f["shape"]))
            for k, f in self.features.items()
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features
