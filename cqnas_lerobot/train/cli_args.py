"""cqnas-train's command line: lerobot's `parser.wrap` steps (plugins, `--config_path`, `--policy.path`),
done here so that a config's own error reaches `main()` with its cause (lerobot's wrapper prints draccus's
outer "Could not decode ..." and exits), and so that `--help` shows the CQN-AS options."""

from __future__ import annotations

import sys
from collections.abc import Sequence

import draccus
from lerobot.configs import parser

from cqnas_lerobot.train.cli_help import print_scoped_help
from cqnas_lerobot.train.config import CQNASTrainConfig

HELP_EPILOG = """
Policy:
  --policy.type cqnas     train a new CQN-AS policy (the only type cqnas-train trains; its options: --policy.* above)
  --policy.path PATH      start from an existing CQN-AS policy folder or hub id instead (+ --policy.* overrides)

Examples:
  cqnas-train --config_path=policies/drawer_open_state.json --dataset.root=outputs/datasets/drawer_open_noisy
  cqnas-train --config_path=<run>/train_config.json --resume=true [--online_steps=<larger budget>]
"""


def print_help(cli_args: Sequence[str]) -> None:
    """LeRobot's scoped help, one line per option; without a policy choice it is scoped to cqnas (else no
    --policy.* is listed)."""
    args = list(cli_args)
    if not parser.get_type_arg("policy", args) and not parser.get_path_arg("policy", args):
        args.append("--policy.type=cqnas")
    print_scoped_help(CQNASTrainConfig, args)
    print(HELP_EPILOG)


def parse_train_config(argv: Sequence[str] | None = None) -> CQNASTrainConfig:
    """The config from the command line, as `lerobot.configs.parser.wrap` builds it; draccus's and the
    config's own exceptions propagate (with their causes) instead of being printed here."""
    cli_args = list(sys.argv[1:] if argv is None else argv)
    for plugin_arg, plugin_path in parser.parse_plugin_args(parser.PLUGIN_DISCOVERY_SUFFIX, cli_args).items():
        parser.load_plugin(plugin_path)
        cli_args = parser.filter_arg(plugin_arg, cli_args)
    if "--help" in cli_args or "-h" in cli_args:
        print_help(cli_args)
        sys.exit(0)
    config_path = parser.parse_arg("config_path", cli_args)
    path_fields = CQNASTrainConfig.__get_path_fields__()
    cli_args = parser.filter_path_args(path_fields, cli_args)
    if config_path:
        config_path = parser.extract_path_fields_from_config(config_path, path_fields)
        cli_args = parser.filter_arg("config_path", cli_args)
    return draccus.parse(config_class=CQNASTrainConfig, config_path=config_path, args=cli_args)
