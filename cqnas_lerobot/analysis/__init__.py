"""Demonstration analysis (notebooks/demo_analysis.ipynb): per-episode jitter and noise, the critic along
a demonstration, learning curves across seeds, the campaign's committed records. Figures:
cqnas_lerobot.analysis.plots."""

from cqnas_lerobot.analysis.campaign_records import load_records, record_curves
from cqnas_lerobot.analysis.critic_probe import CriticProbe, load_policy, probe_episode, probe_table
from cqnas_lerobot.analysis.curves import (
    aggregate_curves,
    final_scores,
    find_runs,
    load_run,
    metric_curve,
    run_curve,
    score_summary,
)
from cqnas_lerobot.analysis.episodes import (
    dataset_config,
    dataset_configs,
    episode_table,
    load_datasets,
    preset_summary,
)
from cqnas_lerobot.analysis.signals import action_jerk, high_frequency_energy, noise_std

__all__ = [
    "CriticProbe",
    "action_jerk",
    "aggregate_curves",
    "dataset_config",
    "dataset_configs",
    "episode_table",
    "final_scores",
    "find_runs",
    "high_frequency_energy",
    "load_datasets",
    "load_policy",
    "load_records",
    "load_run",
    "metric_curve",
    "noise_std",
    "preset_summary",
    "probe_episode",
    "probe_table",
    "record_curves",
    "run_curve",
    "score_summary",
]
