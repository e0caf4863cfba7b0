"""Pre/post-processors of CQN-AS: LeRobot's default steps plus a camera resize, with widened action stats."""

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    EnvTransition,
    NormalizerProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
    TransitionKey,
    UnnormalizerProcessorStep,
    batch_to_transition,
)
from lerobot.processor.factory import make_policy_processor_pipelines

from cqnas_lerobot import batch_layout
from cqnas_lerobot.policy.bc_prior import KeepRawObservationStep
from cqnas_lerobot.policy.configuration_cqnas import CQNASConfig
from cqnas_lerobot.policy.observation_check import CheckObservationShapesStep


@ProcessorStepRegistry.register("cqnas_image_resize")
@dataclass
class ImageResizeProcessorStep(ObservationProcessorStep):
    """Resizes every camera (observation.image / observation.images.*) to size x size.

    Works on [B, C, H, W] and [B, T, C, H, W] (frame windows); uint8 stays uint8, float stays float.
    """

    size: int = 84

    def observation(self, observation: dict) -> dict:
        out = dict(observation)
        for key, x in observation.items():
            if not batch_layout.is_image_key(key) or not isinstance(x, torch.Tensor) or x.dim() < 3:
                continue
            if x.shape[-2:] == (self.size, self.size):
                continue
            lead = x.shape[:-3]
            y = x.reshape(-1, *x.shape[-3:]).float()
            y = F.interpolate(
                y, size=(self.size, self.size), mode="bilinear", antialias=True, align_corners=False
            )
            y = (
                y.round().clamp(0, 255).to(torch.uint8)
                if x.dtype == torch.uint8
                else y.clamp(0.0, 1.0).to(x.dtype)
            )
            out[key] = y.reshape(*lead, *y.shape[-3:])
        return out

    def get_config(self) -> dict[str, Any]:
        return {"size": self.size}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = features.get(PipelineFeatureType.OBSERVATION, {})
        for key, ft in obs.items():
            if batch_layout.is_image_key(key) and len(ft.shape) == 3:
                obs[key] = PolicyFeature(type=ft.type, shape=(ft.shape[0], self.size, self.size))
        return features


def layout_batch_to_transition(batch: dict[str, Any]) -> EnvTransition:
    """LeRobot's batch_to_transition, keeping the batch layout's own per-sample keys (demo, terminal,
    bc_proposal), which it would drop, as complementary data: the device step moves them with the rest and
    transition_to_batch puts them back, so the loss reads every key the sampler gave."""
    transition = batch_to_transition(batch)
    carried = {k: batch[k] for k in batch_layout.CARRIED_KEYS if k in batch}
    if carried:
        extra = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        transition[TransitionKey.COMPLEMENTARY_DATA] = {**extra, **carried}
    return transition


def carry_layout_keys(preprocessor: PolicyProcessorPipeline) -> PolicyProcessorPipeline:
    """The training preprocessor: `preprocessor` whose batch converter keeps the layout's keys (a converter is
    not saved with the pipeline, so it is set on every load: a --policy.path run's preprocessor too)."""
    preprocessor.to_transition = layout_batch_to_transition
    return preprocessor


def widen_action_stats(stats: dict | None, margin: float) -> dict | None:
    """Moves action min/max out by `margin` * (max - min) on each side (RLBench's 20% margin: 0.2)."""
    if not stats or margin == 0 or batch_layout.ACTION not in stats:
        return stats
    action = dict(stats[batch_layout.ACTION])
    if "min" in action and "max" in action:
        low, high = torch.as_tensor(action["min"]).float(), torch.as_tensor(action["max"]).float()
        span = high - low
        action["min"], action["max"] = low - margin * span, high + margin * span
    return {**stats, batch_layout.ACTION: action}


def make_cqnas_pre_post_processors(
    config: CQNASConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Pre: rename -> batch dim -> device -> check the observation's keys and shapes -> (a BC prior: raw copies of the observation) -> resize cameras
    -> normalise (state z-score, action to [-1, 1]). Post: unnormalise the action -> cpu. Action min/max are
    widened by `config.action_margin` first."""
    stats = widen_action_stats(dataset_stats, config.action_margin)
    features = {**config.input_features, **config.output_features}
    raw = [KeepRawObservationStep(keys=sorted(config.input_features))] if config.bc_policy_path else []
    return make_policy_processor_pipelines(
        input_steps=[
            RenameObservationsProcessorStep(rename_map={}),
            AddBatchDimensionProcessorStep(),
            DeviceProcessorStep(device=config.device),
            CheckObservationShapesStep(features=dict(config.input_features)),  # lerobot-eval's envs too
            *raw,
            ImageResizeProcessorStep(size=config.image_size),
            NormalizerProcessorStep(features=features, norm_map=config.normalization_mapping, stats=stats),
        ],
        output_steps=[
            UnnormalizerProcessorStep(
                features=config.output_features, norm_map=config.normalization_mapping, stats=stats
            ),
            DeviceProcessorStep(device="cpu"),
        ],
    )
