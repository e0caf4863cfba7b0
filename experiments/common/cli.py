"""The arguments every experiment script takes, and turning options into command-line flags."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from experiments.common.spec import DEFAULT_CACHE, DEFAULT_TASKS, ROOT, Method


def parse_args(
    description: str,
    *,
    seeds: int = 5,
    tasks: list[str] | None = None,
    offline_steps: int,
    online_steps: int,
    eval_episodes: int,
    out: str,
    dataset_episodes: int = 20,
    methods: list[str] | None = None,
    extra=None,
    argv: list[str] | None = None,
) -> argparse.Namespace:
    """The arguments every script takes (defaults from the script's top); `extra(parser)` adds its own."""
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default=str(seeds), help="N (seeds 0..N-1) or a comma list, e.g. 0,3,4")
    p.add_argument(
        "--tasks",
        nargs="+",
        default=tasks or DEFAULT_TASKS,
        help="Meta-World v3 tasks ('none': no state runs)",
    )
    p.add_argument("--offline_steps", type=int, default=offline_steps, help="gradient updates on the demos")
    p.add_argument("--online_steps", type=int, default=online_steps, help="online env steps (1 update each)")
    p.add_argument("--eval_episodes", type=int, default=eval_episodes, help="greedy episodes per evaluation")
    p.add_argument("--eval_freq", type=int, default=0, help="cqnas-train --eval_freq (0: at phase ends only)")
    p.add_argument("--out", type=Path, default=ROOT / out, help="results folder")
    p.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="dataset cache (shared by the scripts)")
    p.add_argument("--dataset_episodes", type=int, default=dataset_episodes, help="episodes per dataset")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="extra cqnas-train override, e.g. --set policy.hidden_dim=256 --set env.episode_length=100",
    )  # fmt: skip
    p.add_argument("--methods", nargs="+", default=methods, help="run only these methods (names)")
    p.add_argument("--inprocess", action="store_true", help="run the tools in this process (no start-up)")
    p.add_argument("--eval_modes", action="store_true",
                   help="after each run, evaluate its final policy in every execution mode (experiments/common/modes.py)")  # fmt: skip
    p.add_argument("--rerun_for_modes", action="store_true",
                   help="with --eval_modes: train again a finished run that has no per-mode results and whose "
                   "policy folder is gone (its earlier results kept in the record under earlier_run)")  # fmt: skip
    p.add_argument(
        "--records", type=Path, default=None, metavar="DIR",
        help="also keep each finished run's JSON record here (e.g. under results/, committed); a record found "
        "here counts as done, so a campaign continues on a fresh clone where the last launch stopped",
    )  # fmt: skip
    p.add_argument(
        "--reuse_from", nargs="+", type=Path, default=None, metavar="OUT",
        help="other experiments' --out folders: a cqnas-train run with the same command is not run again",
    )  # fmt: skip
    if extra is not None:
        extra(p)
    args = p.parse_args(argv)
    args.tasks = [t for t in args.tasks if t.lower() != "none"]
    args.seed_list = parse_seeds(args.seeds)
    args.set_dict = parse_overrides(args.overrides)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return args


def parse_seeds(text: str) -> list[int]:
    """`N` -> seeds 0..N-1; `a,b,...` -> those seeds (`2,` is seed 2 alone). No seed at all is refused."""
    text = str(text).strip()
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()] if "," in text else list(range(int(text)))
    except ValueError:
        seeds = None
    if not seeds or min(seeds) < 0:
        raise SystemExit(f"--seeds {text!r}: runs no seed; give a count N >= 1 (seeds 0..N-1) or a list, "
                         "e.g. 0,3,4 (seed 0 alone: 0,)")  # fmt: skip
    return seeds


def parse_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.removeprefix("--").partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        out[key] = value
    return out


def flags(options: dict) -> list[str]:
    """{"policy.hidden_dim": 128} -> ["--policy.hidden_dim=128"] (bools as true/false)."""
    out = []
    for key, value in options.items():
        if isinstance(value, bool):
            value = str(value).lower()
        out.append(f"--{key}={value}")
    return out


def select_methods(methods: list[Method], names: list[str] | None) -> list[Method]:
    if not names:
        return methods
    unknown = set(names) - {m.name for m in methods}
    if unknown:
        raise SystemExit(f"unknown --methods {sorted(unknown)}; known: {[m.name for m in methods]}")
    return [m for m in methods if m.name in names]


def script_command(script: str, argv: list[str]) -> str:
    return shlex.join([".venv/bin/python", f"experiments/{script}", *argv])


def add_act_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--act_set", dest="act_overrides", action="append", default=[], metavar="KEY=VALUE",
        help="extra lerobot-train override for ACT, e.g. --act_set policy.dim_model=256 (batch_size too)",
    )  # fmt: skip
