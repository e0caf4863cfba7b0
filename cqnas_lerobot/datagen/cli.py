"""`cqnas-datagen`: roll out a scripted expert through a human-like noise model and write a LeRobot v3
dataset with LeRobot's own writer.

    cqnas-datagen --config_path=datasets_cfg/metaworld_noisy.yaml \\
        --task=push-v3 --dataset.repo_id=local/push_noisy --dataset.root=outputs/datasets/push_noisy

`--suite=metaworld` (metaworld.py) or `--suite=aloha` (gym-aloha transfer-cube / insertion, aloha.py; preset
datasets_cfg/aloha_transfer_cube_noisy.yaml). Interrupting and continuing work the same for both (writer.py).
"""

from __future__ import annotations

import logging
import os
import sys
import traceback

import draccus

from cqnas_lerobot.cli_errors import SETUP_ERRORS, TRACEBACK_ENV, report, run_reporting
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.datagen.writer import EpisodeSource, write_dataset
from cqnas_lerobot.disk_errors import fix_for, write_failure
from cqnas_lerobot.train.cli_checks import one_line_usage_errors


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


PROG = "cqnas-datagen"
USAGE = f"{PROG} [--config_path=FILE] [--<option>=VALUE ...]"
HELP_EPILOG = f"""
Examples:
  {PROG} --task=reach-v3 --obs_type=state --num_episodes=6 --dataset.repo_id=local/reach --dataset.root=outputs/datasets/reach
  {PROG} --config_path=datasets_cfg/metaworld_noisy.yaml --task=push-v3 --dataset.root=outputs/datasets/push_noisy
  (rerun the same command after a kill or a full disk: it continues from the complete episodes)
"""


def print_help(args: list[str]) -> None:
    """One line per option, its text from the config classes' "Args:" (cqnas-train's help formatter)."""
    from cqnas_lerobot.train.cli_help import print_scoped_help

    options = [a for a in args if a not in ("--help", "-h")]
    print_scoped_help(
        GenerateConfig, options, HELP_EPILOG, USAGE, "a YAML / JSON preset (datasets_cfg/*.yaml)"
    )


def refused_write(cfg: GenerateConfig, failure: tuple[str, str | None]) -> str:
    """One line for a write the disk refused: the folder, the reason, and that a rerun continues."""
    from cqnas_lerobot.data.partial import read_progress
    from cqnas_lerobot.datagen.writer import output_root

    root = output_root(cfg)
    try:
        kept = len((read_progress(root) or {}).get("episodes", []))
    except Exception:  # noqa: BLE001 - the count is a courtesy
        kept = 0
    reason, name = failure
    return (
        f"{PROG}: error: could not write --dataset.root={root} ({reason}{f': {name}' if name else ''}): "
        f"{fix_for(reason)}, then rerun the same command: it continues from the {kept} complete episodes "
        f"(or choose another --dataset.root)"
    )


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    args = list(sys.argv[1:] if argv is None else argv)
    if "--help" in args or "-h" in args:
        print_help(args)
        return 0
    with one_line_usage_errors(PROG):
        cfg = run_reporting(lambda: draccus.parse(config_class=GenerateConfig, args=args), PROG, SETUP_ERRORS)
    try:
        summary = generate(cfg)
    except SETUP_ERRORS as e:
        return report(e, PROG)
    except Exception as e:
        if (failure := write_failure(e)) is None:
            raise
        if os.environ.get(TRACEBACK_ENV):
            traceback.print_exception(e)
        print(refused_write(cfg, failure), file=sys.stderr, flush=True)
        return 1
    if summary["interrupted"]:
        return 130 if summary["interrupted"] == "SIGINT" else 143
    return 0


if __name__ == "__main__":
    sys.exit(main())
