"""Data layer: noisy-demo generation, LeRobot dataset loading/validation, and batch_layout samplers."""

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import (
    DatasetValidationError,
    OfflineData,
    build_buffer,
    estimate_cache_bytes,
    load_dataset,
    policy_stats,
)
from cqnas_lerobot.data.sampler import DemoSampler, EpisodeBuffer, discounted_return

__all__ = [
    "DatasetConfig",
    "DatasetValidationError",
    "DemoSampler",
    "EpisodeBuffer",
    "OfflineData",
    "build_buffer",
    "discounted_return",
    "estimate_cache_bytes",
    "load_dataset",
    "policy_stats",
]
