"""An env whose observation differs from the policy's inputs is refused in one line naming the key, both shapes
and the flag, before LeRobot's normaliser says "size of tensor a (4) must match ... (39)" (issue 40)."""

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from cqnas_lerobot.policy.observation_check import (
    CheckObservationShapesStep,
    ObservationMismatchError,
    check_observation_shapes,
)

FEATURES = {
    "observation.state": PolicyFeature(FeatureType.STATE, (39,)),
    "observation.images.corner2": PolicyFeature(FeatureType.VISUAL, (3, 84, 84)),
}


def test_the_hand_state_against_a_full_state_policy_names_the_flag():
    observation = {
        "observation.state": torch.zeros(1, 4),
        "observation.images.corner2": torch.zeros(1, 3, 64, 64),
    }
    with pytest.raises(ObservationMismatchError) as info:
        check_observation_shapes(FEATURES, observation)
    assert str(info.value) == (
        "observation.state: the policy was trained on shape (39,), the env gives (4,): evaluate in the env the "
        "policy was trained in (with --env.type=cqnas_metaworld pass --env.state_type=full (full: 39, hand: 4))"
    )


def test_a_missing_camera_and_a_matching_observation():
    with pytest.raises(ObservationMismatchError, match="reads observation.images.corner2 .* lacks"):
        check_observation_shapes(FEATURES, {"observation.state": torch.zeros(2, 39)})
    check_observation_shapes(  # another camera size passes: the preprocessor resizes
        FEATURES,
        {"observation.state": torch.zeros(2, 39), "observation.images.corner2": torch.zeros(2, 3, 64, 64)},
    )


def test_the_step_round_trips_its_config_and_checks():
    step = CheckObservationShapesStep(features=FEATURES)
    again = CheckObservationShapesStep(**step.get_config())
    assert again.features == FEATURES
    with pytest.raises(ObservationMismatchError):
        again.observation(
            {"observation.state": torch.zeros(1, 4), "observation.images.corner2": torch.zeros(1, 3, 8, 8)}
        )


def test_a_saved_preprocessor_refuses_the_wrong_state_size(tmp_path):
    """As lerobot-eval loads it: the policy folder's preprocessor (policy_preprocessor.json) runs the check
    before its normaliser, so an env with a 4-d state gets the one line, not LeRobot's tensor-size error."""
    from lerobot.processor import PolicyProcessorPipeline

    from cqnas_lerobot.policy import CQNASConfig
    from cqnas_lerobot.policy.processor_cqnas import make_cqnas_pre_post_processors

    config = CQNASConfig(
        input_features={"observation.state": FEATURES["observation.state"]},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
        device="cpu",
    )
    stats = {
        "observation.state": {"mean": torch.zeros(39), "std": torch.ones(39)},
        "action": {"min": -torch.ones(4), "max": torch.ones(4)},
    }
    pre, _ = make_cqnas_pre_post_processors(config, stats)
    pre.save_pretrained(tmp_path)
    loaded = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    assert loaded({"observation.state": torch.zeros(39)})["observation.state"].shape == (1, 39)
    with pytest.raises(
        ObservationMismatchError, match=r"^observation.state: .* \(39,\), the env gives \(4,\)"
    ):
        loaded({"observation.state": torch.zeros(4)})
