"""The behaviour-cloning baseline: LeRobot's ACT trained by lerobot-train and evaluated by lerobot-eval."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
from pathlib import Path

import numpy as np

from experiments.common import launch, spec
from experiments.common.cli import flags, parse_overrides
from experiments.common.datasets import Dataset, act_dataset, dataset, dataset_brief
from experiments.common.spec import EVAL_SEED, OBSERVATIONS, ROOT, Run

ACT_PLUGIN = "experiments.baselines.act_state_env"  # --env.type=cqnas_metaworld_envstate for state-only ACT
ACT_SAVE_FREQ = 500  # lerobot-train checkpoints: an interrupted ACT run goes on from the last one
# lerobot-train plugin: the dataset's numeric columns held in memory, the same items ~3x faster per ACT update
ACT_DATA_PLUGIN = {"dataset.discover_packages_path": "experiments.baselines.memory_columns"}


def act_train_args(args, run: Run, data: Dataset, out_dir: Path, act: dict, steps: int, batch: int) -> list:
    options = {
        "dataset.repo_id": data.repo_id,
        "dataset.root": data.root,
        "policy.type": "act",
        "policy.device": "cpu",
        "policy.push_to_hub": False,
        "steps": steps,
        "batch_size": batch,
        "num_workers": 0,
        "save_freq": min(steps, ACT_SAVE_FREQ),
        "log_freq": max(1, min(50, steps)),
        "env_eval_freq": 0,
        "output_dir": out_dir,
        "seed": run.seed,
        "wandb.enable": False,
        **ACT_DATA_PLUGIN,
        **act,
    }  # num_workers 0: one core; --act_set num_workers=1 loads batches in a second process
    episodes = data.successful_episodes
    out = flags(options)
    if episodes and len(episodes) < len(data.summary.get("per_episode", [])):
        out.insert(2, f"--dataset.episodes=[{','.join(map(str, episodes))}]")  # BC on the successful demos
    return out


def _plugin_env() -> dict:
    """PYTHONPATH with the project root: lerobot-train / lerobot-eval import this checkout's plugins, also
    where the venv installed another checkout (a worktree) or none (a copied tree)."""
    return {"PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def act_eval_args(args, run: Run, policy_dir: Path, out_dir: Path, episode_length: int,
                  seed: int = EVAL_SEED) -> tuple[list, dict]:  # fmt: skip
    """lerobot-eval's arguments (its --seed: episode i starts from seed + i) and extra environment."""
    o = OBSERVATIONS[run.obs]
    env = {"env.type": o.eval_env_type, "env.task": run.task, "env.episode_length": episode_length}
    env.update({f"env.{k}": v for k, v in o.env_args.items()})
    extra_env = {}
    if run.obs == "state":  # the plugin env copies the state into observation.environment_state
        env = {"env.discover_packages_path": ACT_PLUGIN, **env, "env.type": "cqnas_metaworld_envstate"}
        extra_env.update(_plugin_env())
    options = {
        "policy.path": policy_dir, "policy.device": "cpu", **env, "eval.n_episodes": args.eval_episodes,
        "eval.batch_size": 1, "eval.use_async_envs": False, "seed": seed, "output_dir": out_dir,
    }  # fmt: skip
    return flags(options), extra_env


def train_act(args, run: Run, run_dir: Path, steps: int | None = None) -> dict:
    """Behaviour cloning with LeRobot's ACT: lerobot-train on the same dataset for as many updates as
    CQN-AS makes (offline_steps + online_steps x utd_ratio; or `steps`) at the same samples per update
    (2 x batch_size: CQN-AS samples batch_size from all data + batch_size demos), then lerobot-eval on the
    same held-out seeds."""
    act_set = parse_overrides(getattr(args, "act_overrides", []))
    act = {**getattr(args, "act_config", {}), **act_set}
    steps = steps or cqnas_updates(args, run)
    batch = int(act_set.get("batch_size", 2 * int(train_option(args, run, "batch_size"))))
    act.pop("batch_size", None)
    episode_length = int(train_option(args, run, "env.episode_length"))
    data = act_dataset(dataset(args, run.task, run.noise, run.obs), run.obs)
    train_dir, eval_dir = run_dir / "train", run_dir / "eval"
    train_args = act_train_args(args, run, data, train_dir, act, steps, batch)
    last = train_dir / "checkpoints" / "last"
    policy_dir = last / "pretrained_model"
    inproc = args.inprocess
    eval_wall = None
    reached = checkpoint_step(last)
    walls = run_dir / "train_wall_s.txt"  # one line per launch: the run's cost over all of them
    if reached is None or reached < steps:
        if reached is not None and (last / "training_state").is_dir():  # interrupted: lerobot-train --resume
            resume = [
                f"--config_path={policy_dir / 'train_config.json'}",
                "--resume=true",
                *flags(ACT_DATA_PLUGIN),
            ]
            log = run_dir / f"train_resume_{reached}.log"
            launch.run_counted("lerobot-train", resume, log, inproc, walls, env=_plugin_env())
        else:
            shutil.rmtree(run_dir, ignore_errors=True)
            launch.run_counted(
                "lerobot-train", train_args, run_dir / "train.log", inproc, walls, env=_plugin_env()
            )
    train_wall = launch.counted_wall(walls)
    eval_args, eval_env = act_eval_args(args, run, policy_dir, eval_dir, episode_length)
    if not (eval_dir / "eval_info.json").exists():
        shutil.rmtree(eval_dir, ignore_errors=True)
        eval_wall = launch.run_tool("lerobot-eval", eval_args, run_dir / "eval.log", inproc, env=eval_env)
    info = json.loads((eval_dir / "eval_info.json").read_text())
    successes = [bool(s) for task in info.get("per_task", []) for s in task["metrics"].get("successes", [])]
    success = info["overall"]["pc_success"] / 100.0
    updt = _act_update_seconds(run_dir)  # in-process (no log): the training wall-clock
    updt = updt or (train_wall / steps if train_wall else None)
    if not spec.KEEP_CHECKPOINTS:
        shutil.rmtree(train_dir / "checkpoints" / "last" / "training_state", ignore_errors=True)
    env_prefix = " ".join(f"{k}={shlex.quote(v)}" for k, v in eval_env.items())
    return {
        "offline_success": success,  # BC is offline only: its offline and final success are the same
        "final_success": success,
        "updates": steps,
        "env_steps": 0,
        "batch_size": batch,
        "updates_per_s": 1.0 / updt if updt else None,
        "final_successes": successes or None,
        "wall_s": None if train_wall is None else train_wall + (eval_wall or 0.0),
        "train_wall_s": train_wall,
        "eval_wall_s": eval_wall,
        "command": "PYTHONPATH=. " + shlex.join(["lerobot-train", *train_args]) + "  &&  "
        + (env_prefix + " " if env_prefix else "") + shlex.join(["lerobot-eval", *eval_args]),
        "run_dir": str(run_dir),
        "policy_dir": str(policy_dir),
        "config": json.loads((policy_dir / "train_config.json").read_text()),  # lerobot-train's, resolved
        "dataset": dataset_brief(data),
        "launcher": "inprocess" if inproc else "subprocess",
    }  # fmt: skip


def cqnas_updates(args, run: Run) -> int:
    """The updates a cqnas-train run of this budget makes (train/config.py's count, at the run's utd_ratio)."""
    from dataclasses import fields

    from cqnas_lerobot.train.config import CQNASTrainConfig, planned_updates

    try:
        utd = float(train_option(args, run, "utd_ratio"))
    except KeyError:  # not in the config file: cqnas-train's default
        utd = next(f.default for f in fields(CQNASTrainConfig) if f.name == "utd_ratio")
    return max(1, planned_updates(args.offline_steps, args.online_steps, utd))


def train_option(args, run: Run, key: str):
    """A cqnas-train option as a run would see it: --set, else the CPU size, else the config file."""
    o = OBSERVATIONS[run.obs]
    if key in args.set_dict:
        return args.set_dict[key]
    if key in o.train_args:
        return o.train_args[key]
    cfg = json.loads((ROOT / o.train_config).read_text())
    for part in key.split("."):
        cfg = cfg[part]
    return cfg


def checkpoint_step(last: Path) -> int | None:
    """The update lerobot-train's last checkpoint was saved at (checkpoints/last -> 005300), None if none."""
    return int(last.resolve().name) if last.exists() else None


def _train_logs(run_dir: Path) -> list[Path]:
    return sorted(Path(run_dir).glob("train*.log"))  # train.log, then train_resume_<step>.log per resume


def _act_update_seconds(run_dir: Path) -> float | None:
    """Mean update + data seconds from lerobot-train's log lines (`updt_s:... data_s:...`)."""
    text = "".join(log.read_text() for log in _train_logs(run_dir))
    updt = [float(x) for x in re.findall(r"updt_s:([0-9.]+)", text)]
    data = [float(x) for x in re.findall(r"data_s:([0-9.]+)", text)]
    if not updt:
        return None
    return float(np.mean(updt) + (np.mean(data) if data else 0.0))
