"""Checks of cqnas-train's command line that need the raw arguments (cli.py calls them before `prepare`).

- an unknown or malformed flag: argparse prints the whole usage (~480 lines) and exits 2; here it is one line
  naming the flag (and the nearest known ones), exit code 1, as every other user error;
- a `--config_path` file that is not valid JSON (a train_config.json cut short): one line naming the file,
  instead of json's "Unterminated string starting at: line 12 column 21";
- `--config_path=<folder>/train_config.json --resume=true` where that folder is a run folder other than the
  `output_dir` it records (the folder was copied or moved): the run resumed is the folder the config is in,
  and a line says so (the recorded output_dir would otherwise win: the original's checkpoints would rotate
  and its logs be rewritten while the copy stays untouched).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from unittest import mock

from cqnas_lerobot.train.config_file import TRAIN_CONFIG_NAME, read_json


def flag_value(argv: Sequence[str], name: str) -> str | None:
    """The value of `--name=value` or `--name value` in `argv` (the last one given), else None."""
    value = None
    for i, arg in enumerate(argv):
        if arg.startswith(f"--{name}="):
            value = arg.split("=", 1)[1]
        elif arg == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
    return value


def _usage_error(prog: str) -> Callable:
    def error(parser: argparse.ArgumentParser, message: str):
        hints = []
        for flag in re.findall(r"(--[\w.\-]+)", message.split(":", 1)[-1]):
            known = [s for s in getattr(parser, "_option_string_actions", {}) if s.startswith("--")]
            close = difflib.get_close_matches(flag.split("=")[0], known, n=1, cutoff=0.75)
            if close:
                hints.append(f"{flag.split('=')[0]}: did you mean {close[0]}?")
        hint = f" ({'; '.join(hints)})" if hints else ""
        raise ValueError(f"{message}{hint}: `{prog} --help` lists every option")

    return error


@contextlib.contextmanager
def one_line_usage_errors(prog: str):
    """Inside: an argparse error (unrecognized arguments, a missing value) raises ValueError with one line
    instead of printing the usage and exiting 2."""
    with mock.patch.object(argparse.ArgumentParser, "error", _usage_error(prog)):
        yield


def check_config_file(argv: Sequence[str]) -> None:
    """`--config_path` must name a readable JSON file (YAML is left to draccus)."""
    path = flag_value(argv, "config_path")
    if not path or Path(path).suffix.lower() != ".json" or not Path(path).is_file():
        return  # a missing file: LeRobot's parser names it
    read_json(Path(path), "--config_path")


def resume_the_copy(cfg, argv: Sequence[str], prog: str = "cqnas-train") -> Path | None:
    """With `--resume=true --config_path=<folder>/train_config.json` and no `--output_dir`: when <folder> is a
    run folder (it holds checkpoints/) other than the output_dir the file records, resume <folder> itself.
    Returns the folder adopted (None: nothing changed)."""
    config_path = flag_value(argv, "config_path")
    if not cfg.resume or not config_path or flag_value(argv, "output_dir") is not None:
        return None
    folder = Path(config_path).parent
    if Path(config_path).name != TRAIN_CONFIG_NAME or not (folder / "checkpoints").is_dir():
        return None
    recorded = cfg.output_dir
    if recorded is not None and Path(recorded).resolve() == folder.resolve():
        return None
    cfg.output_dir = folder
    print(
        f"{prog}: --config_path={config_path} is in the run folder {folder}, which it records as "
        f"--output_dir={recorded} (a copied or moved run): resuming {folder} (pass --output_dir={recorded} to "
        f"resume that folder instead)",
        file=sys.stderr,
        flush=True,
    )
    return folder
