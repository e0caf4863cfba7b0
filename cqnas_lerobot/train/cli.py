"""cqnas-train: pretrain CQN-AS on demonstrations, fine-tune it online, export it for LeRobot.

    cqnas-train --config_path=policies/drawer_open_state.json --dataset.root=outputs/datasets/drawer_open_noisy

Parse the config (bad input: one line naming the field and the fix), build the Trainer (cqnas_lerobot/train/
trainer.py: dataset, policy and env checked against each other before any update), run it.
"""

from __future__ import annotations

import json
import os
import sys

import torch
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed

from cqnas_lerobot.cli_errors import SETUP_ERRORS, UserError, run_reporting
from cqnas_lerobot.disk_errors import write_failure
from cqnas_lerobot.run_lock import FolderLock, NoLock
from cqnas_lerobot.train.checkpoint import refused_write
from cqnas_lerobot.train.cli_args import parse_train_config
from cqnas_lerobot.train.cli_checks import check_config_file, one_line_usage_errors, resume_the_copy
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.stopping import (
    handle_stop_signals,
    stop_line,
    stop_signal,
    stops_at_consistent_points,
)
from cqnas_lerobot.train.trainer import Trainer

PROG = "cqnas-train"
__all__ = ["Trainer", "main", "prepare", "train"]


def run_lock(cfg: CQNASTrainConfig) -> FolderLock | NoLock:
    """One writer per run folder; only the main process of a multi-GPU launch takes the lock."""
    if int(os.environ.get("RANK", "0")) != 0:
        return NoLock()
    return FolderLock(cfg.output_dir, PROG, "--output_dir").acquire()


def prepare(cfg: CQNASTrainConfig) -> Trainer:
    """Everything before the first update: checks (bad input fails here, in seconds), dataset, policy. The
    returned trainer holds the run folder's lock (`trainer.run_lock`) until `train` / `main` release it."""
    cfg.validate_values()  # before anything is written: no run folder for a bad flag
    lock = run_lock(cfg)
    try:
        cfg.validate_output_dir()  # under the lock: no second writer can start between check and use
        if int(os.environ.get("RANK", "0")) == 0:  # the run folder first, so a long run can be found at once
            print(f"cqnas-train: run folder {cfg.output_dir}", flush=True)
        if cfg.num_threads:
            torch.set_num_threads(cfg.num_threads)
        set_seed(cfg.seed)
        return Trainer(cfg, run_lock=lock)
    except BaseException:
        lock.release()
        raise


def train(cfg: CQNASTrainConfig) -> dict:
    """The whole run for a config (the CLI, tests and experiments all come through here)."""
    trainer = prepare(cfg)
    with trainer.run_lock:
        summary = trainer.run()
    if summary:  # the other processes of a multi-GPU launch return an empty summary
        print(json.dumps(summary, indent=2))
    return summary


def parse_command_line() -> CQNASTrainConfig:
    """The config from sys.argv; a flag argparse rejects, or a --config_path that is not valid JSON, is one
    line (cli_checks.py); a copied run folder resumed through its own train_config.json resumes itself."""
    argv = sys.argv[1:]
    check_config_file(argv)
    with one_line_usage_errors(PROG):
        cfg = parse_train_config(argv)
    resume_the_copy(cfg, argv, PROG)
    return cfg


def run_reporting_refused_writes(trainer: Trainer) -> dict:
    """`trainer.run()`; a write the disk refuses (full, read-only) becomes one line naming the file or the
    run folder, with the command that continues the run (its checkpoints are complete or absent)."""
    try:
        return trainer.run()
    except Exception as exc:
        if isinstance(exc, UserError) or (failure := write_failure(exc)) is None:
            raise
        where = failure[1] or f"in {trainer.run_dir}"
        raise refused_write(trainer.run_dir, where, failure[0]) from exc


def main() -> None:
    """Bad input ends with one line naming the field and the fix (the last line printed, exit code 1);
    a failure inside training keeps its traceback (a bug), unless it is a UserError (e.g. the hub push).
    A stop (Ctrl-C, SIGTERM) ends with the line saying what is saved and how to resume (exit 130 / 143)."""
    register_third_party_plugins()  # `lerobot_env_*` packages register their --env.type (as in lerobot-eval)
    trainer = None
    with handle_stop_signals():
        try:
            cfg = run_reporting(parse_command_line, PROG, SETUP_ERRORS)
            trainer = run_reporting(lambda: prepare(cfg), PROG, SETUP_ERRORS)
            with trainer.run_lock, stops_at_consistent_points():  # a stop waits for a consistent point
                summary = run_reporting(lambda: run_reporting_refused_writes(trainer), PROG, (UserError,))
        except Exception as exc:
            if stop_signal() is None:  # a bug: its traceback
                raise
            stop = exc  # what a stop broke on its way (an env worker that SIGTERM ended)
        except KeyboardInterrupt as exc:
            stop = exc
        else:
            stop = None
    if stop is not None:
        line, code = stop_line(PROG, trainer, stop)
        print(line, file=sys.stderr, flush=True)
        sys.exit(code)
    if summary:
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
