"""`cqnas-datagen`: roll out a scripted expert through a human-like noise model and write a LeRobot v3
dataset with LeRobot's own writer.

    cqnas-datagen --config_path=datasets_cfg/metaworld_noisy.yaml \\
        --task=push-v3 --dataset.repo_id=local/push_noisy --dataset.root=outputs/datasets/push_noisy

`--suite=metaworld` (metaworld.py) or `--suite=aloha` (gym-aloha transfer-cube / insertion, aloha.py; preset
datasets_cfg/aloha_transfer_cube_noisy.yaml). Interrupting and continuing work the same for both (writer.py).
"""

from __future__ import annotations

import logging
import sys

import draccus

from cqnas_lerobot.cli_errors import SETUP_ERRORS, report, run_reporting
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.datagen.writer import EpisodeSource, write_dataset


def episode_source(cfg: GenerateConfig) -> EpisodeSource:
    # imported per suite: each loads its own simulator (Meta-World, or gym-aloha and dm_control)
    if cfg.suite == "aloha":
        from cqnas_lerobot.datagen.aloha import AlohaSource

        return AlohaSource(cfg)
    from cqnas_lerobot.datagen.metaworld import MetaWorldSource

    return MetaWorldSource(cfg)


def generate(cfg: GenerateConfig) -> dict:
    """Write (or continue) the dataset `cfg` describes; returns the run summary."""
    return write_dataset(cfg, episode_source)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    cfg = run_reporting(
        lambda: draccus.parse(config_class=GenerateConfig, args=argv), "cqnas-datagen", SETUP_ERRORS
    )
    try:
        summary = generate(cfg)
    except SETUP_ERRORS as e:
        return report(e, "cqnas-datagen")
    if summary["interrupted"]:
        return 130 if summary["interrupted"] == "SIGINT" else 143
    return 0


if __name__ == "__main__":
    sys.exit(main())
