"""cqnas-train: pretrain CQN-AS on demonstrations, fine-tune it online, export it for LeRobot.

    cqnas-train --config_path=policies/drawer_open_state.json --dataset.root=outputs/datasets/drawer_open_noisy

Parse the config (bad input: one line naming the field and the fix), build the Trainer (cqnas_lerobot/train/
trainer.py: dataset, policy and env checked against each other before any update), run it.
"""

from __future__ import annotations

import json
import os

import torch
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed

from cqnas_lerobot.cli_errors import SETUP_ERRORS, UserError, run_reporting
from cqnas_lerobot.train.cli_args import parse_train_config
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.stopping import sigterm_as_interrupt
from cqnas_lerobot.train.trainer import Trainer

PROG = "cqnas-train"
__all__ = ["Trainer", "main", "prepare", "train"]


def prepare(cfg: CQNASTrainConfig) -> Trainer:
    """Everything before the first update: checks (bad input fails here, in seconds), dataset, policy."""
    cfg.validate()
    if int(os.environ.get("RANK", "0")) == 0:  # the run folder first, so a long run can be found at once
        print(f"cqnas-train: run folder {cfg.output_dir}", flush=True)
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    set_seed(cfg.seed)
    return Trainer(cfg)


def train(cfg: CQNASTrainConfig) -> dict:
    """The whole run for a config (the CLI, tests and experiments all come through here)."""
    summary = prepare(cfg).run()
    if summary:  # the other processes of a multi-GPU launch return an empty summary
        print(json.dumps(summary, indent=2))
    return summary


def main() -> None:
    """Bad input ends with one line naming the field and the fix (the last line printed, exit code 1);
    a failure inside training keeps its traceback (a bug), unless it is a UserError (e.g. the hub push)."""
    register_third_party_plugins()  # `lerobot_env_*` packages register their --env.type (as in lerobot-eval)
    cfg = run_reporting(parse_train_config, PROG, SETUP_ERRORS)
    trainer = run_reporting(lambda: prepare(cfg), PROG, SETUP_ERRORS)
    with sigterm_as_interrupt():  # a scheduler's stop or `kill` saves the state reached, as Ctrl-C does
        summary = run_reporting(trainer.run, PROG, (UserError,))
    if summary:
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
