"""Shared machinery of the experiment scripts, one module per concern: spec (observations, methods, runs),
cli, launch (the console tools), datasets, cqnas and act (one run of each kind), runs (bookkeeping), evaluation,
stats, report, pipeline (a script's usual end: execute, summarize, report). The names scripts use are
re-exported here (`common.execute`, `common.summarize`, `common.execute_and_report`, ...).

Every script is one command, e.g. `python experiments/main_comparison.py --seeds 5 --out <dir>`, and
takes the same budget arguments (`--seeds --tasks --offline_steps --online_steps --eval_episodes --out`
and `--set key=value` passed on to cqnas-train). A script:

1. generates each (observation, task, noise) dataset once with `cqnas-datagen` into a cache folder
   (`--cache`, shared by all scripts; written to a temporary folder, then renamed),
2. runs every (seed, task, setting, method) with `cqnas-train` (or `lerobot-train` + `lerobot-eval` for
   ACT) as a subprocess, seed-major so a stopped run has balanced results, and writes one JSON per run,
   atomically (tmp + os.replace); a run whose JSON exists is skipped, so a stopped script loses at most
   the run in progress,
3. aggregates the final success rates as the IQM with a 95% stratified bootstrap CI over seeds within
   tasks (cqnas_lerobot.stats), and writes <out>/results.json, <out>/summary.md and <out>/<name>.png.

`--inprocess` runs cqnas-train / cqnas-datagen / lerobot-train / lerobot-eval inside the script's process
(same argument parsing, same entry points): it saves the ~8 s interpreter start-up per run (the tests use
it); the default subprocess is what the reported wall-clock numbers refer to.
"""

from __future__ import annotations

import os

# Before anything imports torch, MuJoCo or the hub client: headless EGL, offline hub, one thread per process.
for _key, _value in {"MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}.items():
    os.environ.setdefault(_key, _value)
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

from experiments.common import launch  # noqa: E402
from experiments.common.act import train_act  # noqa: E402
from experiments.common.cli import (  # noqa: E402
    add_act_args,
    flags,
    parse_args,
    parse_overrides,
    parse_seeds,
    script_command,
    select_methods,
)
from experiments.common.cqnas import cqnas_args, read_cqnas_run, train_cqnas  # noqa: E402
from experiments.common.datasets import Dataset, act_dataset, dataset, dataset_brief, dataset_ref  # noqa: E402
from experiments.common.evaluation import evaluate_exported  # noqa: E402
from experiments.common.files import resolve, write_json, write_record, write_text  # noqa: E402
from experiments.common.pipeline import execute_and_report  # noqa: E402
from experiments.common.report import figure, fmt, markdown_table, plot_bars, write_report  # noqa: E402
from experiments.common.runs import execute, run_records  # noqa: E402
from experiments.common.spec import (  # noqa: E402
    CPU_PIXELS,
    CPU_STATE,
    DEFAULT_CACHE,
    DEFAULT_TASKS,
    EVAL_SEED,
    OBSERVATIONS,
    ROOT,
    Method,
    Observation,
    Run,
    run_paths,
)
from experiments.common.stats import iqm_ci, iqm_gap_ci, score_matrix, summarize  # noqa: E402

__all__ = [
    "CPU_PIXELS", "CPU_STATE", "DEFAULT_CACHE", "DEFAULT_TASKS", "EVAL_SEED", "OBSERVATIONS", "ROOT", "Dataset",
    "Method", "Observation", "Run", "act_dataset", "add_act_args", "cqnas_args", "dataset", "dataset_brief",
    "dataset_ref", "evaluate_exported", "execute", "execute_and_report", "figure", "flags", "fmt", "iqm_ci",
    "iqm_gap_ci", "launch", "markdown_table", "parse_args", "parse_overrides", "parse_seeds", "plot_bars",
    "read_cqnas_run", "resolve", "run_paths", "run_records", "score_matrix", "script_command", "select_methods",
    "summarize", "train_act", "train_cqnas", "write_json", "write_record", "write_report", "write_text",
]  # fmt: skip
