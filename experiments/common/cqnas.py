"""A CQN-AS run: its cqnas-train command, running it, and reading the numbers of its run folder."""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

from cqnas_lerobot.train.checkpoint import latest_checkpoint
from cqnas_lerobot.train.run_log import read_jsonl
from experiments.common import launch, spec
from experiments.common.cli import flags
from experiments.common.datasets import Dataset, dataset, dataset_brief
from experiments.common.spec import EVAL_SEED, OBSERVATIONS, ROOT, Run


def cqnas_args(args, run: Run, run_dir: Path, data: Dataset, extra: dict | None = None) -> list[str]:
    """The cqnas-train arguments of a run: config file < CPU size < method < script extras < --set."""
    o = OBSERVATIONS[run.obs]
    options = {
        "dataset.root": data.root, "dataset.repo_id": data.repo_id, "env.task": run.task,
        "offline_steps": args.offline_steps, "online_steps": args.online_steps, "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes, "eval_seed": EVAL_SEED, "video_episodes": 0,
        "save_freq": args.eval_freq if run.obs == "state" else 0,  # resumable; pixel buffers are too big
        "num_threads": 1, "seed": run.seed, "output_dir": run_dir,
        **o.train_args, **run.method.overrides, **(extra or {}), **args.set_dict,
    }  # fmt: skip
    return [f"--config_path={ROOT / o.train_config}", *flags(options)]


def train_cqnas(args, run: Run, run_dir: Path, extra: dict | None = None) -> dict:
    """cqnas-train one run; an unfinished one goes on from its last checkpoint (cqnas-train --resume), or
    starts afresh if it has none. Read its outputs."""
    data = dataset(args, run.task, run.noise, run.obs)
    train_args = cqnas_args(args, run, run_dir, data, extra)
    walls = run_dir.with_name(run_dir.name + ".wall_s.txt")  # beside: cqnas-train creates the run folder
    if not (run_dir / "summary.json").exists():
        last = latest_checkpoint(run_dir)
        if last is None:
            shutil.rmtree(run_dir, ignore_errors=True)
            walls.unlink(missing_ok=True)
            for stale in _resume_logs(run_dir):
                stale.unlink()
            launch_args, log = train_args, run_dir.with_name(run_dir.name + ".log")
        else:  # stopped mid-run (its launch was stopped)
            launch_args = [*train_args, "--resume=true"]
            log = run_dir.with_name(f"{run_dir.name}.resume_{last.name}.log")
        launch.run_counted("cqnas-train", launch_args, log, args.inprocess, walls)
    record = read_cqnas_run(run_dir)
    if not spec.KEEP_CHECKPOINTS:
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    launches = [run_dir.with_name(run_dir.name + ".log"), *_resume_logs(run_dir)]
    record.update(
        wall_s=launch.counted_wall(walls),
        # fewer counted than made: a launch was killed before its time was written (wall_s is a lower bound)
        launches=sum(log.exists() for log in launches),
        counted_launches=len(walls.read_text().split()) if walls.exists() else 0,
        command=shlex.join(["cqnas-train", *train_args]),
        dataset=dataset_brief(data),
        launcher="inprocess" if args.inprocess else "subprocess",
    )
    return record


def _resume_logs(run_dir: Path) -> list[Path]:
    return sorted(run_dir.parent.glob(f"{run_dir.name}.resume_*.log"))


def read_cqnas_run(run_dir: Path) -> dict:
    """The numbers of a finished cqnas-train run folder (summary.json, eval.jsonl, metrics.jsonl)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    evals = read_jsonl(run_dir / "eval.jsonl")
    metrics = read_jsonl(run_dir / "metrics.jsonl")
    offline = [m for m in metrics if m.get("phase") == "offline" and "updates_per_s" in m]
    online = [m for m in metrics if m.get("phase") == "online" and "env_steps_per_s" in m]
    losses = [m for m in metrics if "td_loss" in m]
    bc = [
        {"update": m["update"], "env_step": m.get("env_step", 0), "acting": m.get("bc_share_acting"),
         "target": m.get("bc_share_target")}
        for m in metrics if "bc_share_target" in m or "bc_share_acting" in m
    ]  # fmt: skip
    curve_keys = ("phase", "update", "env_step", "success_rate", "bc_share")
    return {
        "offline_success": summary["offline_success"],
        "final_success": summary["final_success"],
        "updates": summary["updates"],
        "env_steps": summary["online_steps"],
        "online_episodes": summary["online_episodes"],
        "online_successes": summary["online_successes"],
        "K": summary["K"],
        # running averages over the phase, logged every log_freq updates: the last one covers the phase
        "updates_per_s": offline[-1]["updates_per_s"] if offline else None,
        "online_env_steps_per_s": online[-1]["env_steps_per_s"] if online else None,
        "curve": [{k: e[k] for k in curve_keys if k in e} for e in evals],
        "td_loss_first": losses[0]["td_loss"] if losses else None,
        "td_loss_last": losses[-1]["td_loss"] if losses else None,
        "q_mean_last": losses[-1].get("q_mean") if losses else None,
        "final_successes": next((e["successes"] for e in reversed(evals) if e.get("final")), None),
        **(
            {"bc_share": bc} if bc else {}
        ),  # BC prior: share of decisions that took BC's sequence, over training
        "run_dir": str(run_dir),
        "policy_dir": summary["policy_dir"],
        "config": json.loads((run_dir / "train_config.json").read_text()),  # fully resolved: reruns exactly
    }
