"""Shared machinery of the experiment scripts: datasets, runs, results, statistics, plots, markdown.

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

import argparse
import contextlib
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

for _key, _value in {"MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}.items():
    os.environ.setdefault(_key, _value)
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import numpy as np  # noqa: E402

from cqnas_lerobot.train.run_log import read_jsonl  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CACHE = ROOT / "outputs" / "experiments" / "datasets"
DEFAULT_TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
EVAL_SEED = 100_000  # cqnas-train's held-out evaluation seeds (episode i: EVAL_SEED + i); ACT uses the same
# The CPU-sized CQN-AS state config on top of policies/demo_state.json (K=4, frame stack 1).
CPU_STATE = {"policy.hidden_dim": 128, "batch_size": 64}
CPU_PIXELS: dict = {}  # policies/drawer_open_pixels.json is CPU-sized already (hidden 128, batch 64)
KEEP_CHECKPOINTS = False  # a finished run's checkpoints/ (weights + online replay) are deleted; policy/ stays

ENTRY_POINTS = {  # console script -> module with main()
    "cqnas-datagen": "cqnas_lerobot.data.generate",
    "cqnas-train": "cqnas_lerobot.train.cli",
    "lerobot-train": "lerobot.scripts.lerobot_train",
    "lerobot-eval": "lerobot.scripts.lerobot_eval",
}
ACT_PLUGIN = "experiments.lerobot_plugin"  # --env.type=cqnas_metaworld_envstate for state-only ACT


@dataclass(frozen=True)
class Observation:
    """How one observation setting is generated, trained and evaluated."""

    name: str
    datagen_config: str  # cqnas-datagen preset (its noise is overridden by --noise)
    datagen_args: dict
    train_config: str  # cqnas-train config
    train_args: dict  # CPU-size overrides for cqnas-train
    env_args: dict  # --env.* for lerobot-eval (cqnas-train's come from train_config)
    eval_env_type: str = "cqnas_metaworld"  # lerobot-eval --env.type for ACT: where cqnas-train evaluates


OBSERVATIONS = {
    "state": Observation(
        "state", "datasets_cfg/metaworld_state_noisy.yaml", {}, "policies/demo_state.json", CPU_STATE,
        {"obs_type": "state", "state_type": "full"},
    ),
    "pixels": Observation(  # 84x84 corner2 camera + 4-dim hand state, frame stack 2
        "pixels", "datasets_cfg/metaworld_noisy.yaml", {"state_type": "hand"},
        "policies/drawer_open_pixels.json", CPU_PIXELS,
        {"obs_type": "pixels_agent_pos", "state_type": "hand", "cameras": "[corner2]", "image_size": 84},
    ),
    "aloha_pixels": Observation(  # gym-aloha: 84x84 top camera (one cheap render per step) + 14-dim joints
        "aloha_pixels", "datasets_cfg/aloha_transfer_cube_noisy.yaml", {}, "policies/transfer_cube_pixels.json",
        {}, {"obs_type": "pixels_agent_pos", "camera": "top", "image_size": 84}, eval_env_type="cqnas_aloha",
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Method:
    """A trained agent: `kind` cqnas (cqnas-train + `overrides`) or act (lerobot-train --policy.type=act)."""

    name: str  # folder-safe id
    label: str
    kind: str = "cqnas"
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    """One (setting, method, task, seed) cell; `setting` is what the experiment varies besides the method."""

    setting: str
    method: Method
    task: str
    seed: int
    obs: str = "state"
    noise: str = "noisy"


# ------------------------------------------------------------------------------------------------ CLI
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
    p.add_argument(
        "--records", type=Path, default=None, metavar="DIR",
        help="also keep each finished run's JSON record here (e.g. under results/, committed); a record found "
        "here counts as done, so a campaign continues on a fresh clone where the last session stopped",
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
    text = str(text).strip()
    if "," in text:
        return [int(s) for s in text.split(",") if s.strip()]
    return list(range(int(text)))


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


# -------------------------------------------------------------------------------------- file helpers
def write_json(path: Path, data) -> None:
    """Atomic: write path.tmp, then os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# -------------------------------------------------------------------------------------- launching
def stop_on_sigterm() -> None:
    """SIGTERM -> SystemExit, so `finally` blocks stop the child and no tmp file is left as a result."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))


def run_tool(tool: str, args: list[str], log_path: Path, inprocess: bool, env: dict | None = None) -> float:
    """Run a console script (subprocess, output to log_path) or its main() in this process; wall seconds."""
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if inprocess:
        _run_inprocess(tool, args, env or {})
        return time.perf_counter() - t0
    exe = Path(sys.executable).parent / tool
    cmd = [str(exe) if exe.exists() else tool, *args]
    full_env = {**os.environ, **(env or {})}
    with open(log_path, "w") as log:
        log.write(shlex.join([tool, *args]) + "\n\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=full_env, cwd=ROOT)
        try:
            rc = proc.wait()
        finally:
            if proc.poll() is None:  # interrupted: stop the child too
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
    if rc != 0:
        tail = "".join(log_path.read_text().splitlines(keepends=True)[-25:])
        raise RuntimeError(f"{tool} failed (exit {rc}); log {log_path}:\n{tail}")
    return time.perf_counter() - t0


def _run_inprocess(tool: str, args: list[str], env: dict) -> None:
    import importlib

    if "PYTHONPATH" in env and str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    module = importlib.import_module(ENTRY_POINTS[tool])
    saved_argv, saved_cwd = sys.argv, os.getcwd()
    sys.argv = [tool, *args]
    try:
        os.chdir(ROOT)
        if tool == "cqnas-datagen":
            rc = module.main(args)
        else:
            rc = module.main()
    except SystemExit as e:  # argument errors exit
        rc = e.code
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
    if rc not in (None, 0):
        raise RuntimeError(f"{tool} {shlex.join(args)} failed (exit {rc})")


# ---------------------------------------------------------------------------------------- datasets
@dataclass(frozen=True)
class Dataset:
    root: Path
    repo_id: str
    summary: dict  # cqnas-datagen's summary (success rate, lengths, jerk, per episode)

    @property
    def successful_episodes(self) -> list[int]:
        return [i for i, ep in enumerate(self.summary.get("per_episode", [])) if ep["success"]]


def dataset_ref(args, task: str, noise: str, obs: str) -> Dataset:
    """Where the (obs, task, noise) dataset is cached (generated or not)."""
    name = f"{obs}_{task}_{noise}_{args.dataset_episodes}ep"
    return Dataset(Path(args.cache) / name, f"local/{name}", {})


def dataset(args, task: str, noise: str, obs: str) -> Dataset:
    """The cached dataset for (obs, task, noise), generated with cqnas-datagen on first use."""
    o = OBSERVATIONS[obs]
    name = dataset_ref(args, task, noise, obs).root.name
    cache = Path(args.cache)
    root, summary_path = cache / name, cache / f"{name}.json"
    if summary_path.exists() and (root / "meta" / "info.json").exists():
        return Dataset(root, f"local/{name}", json.loads(summary_path.read_text()))
    tmp = cache / f".tmp-{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.rmtree(root, ignore_errors=True)
    cache.mkdir(parents=True, exist_ok=True)
    tmp_summary = cache / f".tmp-{name}.json"
    gen_args = [
        f"--config_path={ROOT / o.datagen_config}", f"--task={task}", f"--noise={noise}",
        f"--num_episodes={args.dataset_episodes}", f"--dataset.root={tmp}", f"--dataset.repo_id=local/{name}",
        f"--summary_path={tmp_summary}", *flags(o.datagen_args),
    ]  # fmt: skip
    print(f"[data] {name}: cqnas-datagen ...", flush=True)
    run_tool("cqnas-datagen", gen_args, cache / f"{name}.log", args.inprocess)
    summary = json.loads(tmp_summary.read_text())
    summary["command"] = shlex.join(["cqnas-datagen", *gen_args]).replace(str(tmp), str(root))
    os.replace(tmp, root)
    write_json(summary_path, summary)
    tmp_summary.unlink(missing_ok=True)
    return Dataset(root, f"local/{name}", summary)


def act_dataset(data: Dataset, obs: str) -> Dataset:
    """The dataset ACT trains on. Pixels: the same. State: + observation.environment_state (a copy of the
    39-dim state; ACT needs an image or an environment state), with LeRobot's own dataset_tools."""
    if obs != "state":
        return data
    root = data.root.with_name(data.root.name + "_act")
    if (root / "meta" / "stats.json").exists():
        return Dataset(root, data.repo_id + "_act", data.summary)
    from lerobot.datasets.dataset_tools import modify_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

    tmp = root.with_name(".tmp-" + root.name)
    shutil.rmtree(tmp, ignore_errors=True)
    src = LeRobotDataset(data.repo_id, root=data.root)
    states = np.asarray(src.hf_dataset.with_format("numpy")[OBS_STATE], np.float32)
    feature = {**src.meta.features[OBS_STATE], "names": None}
    modify_features(
        src, add_features={OBS_ENV_STATE: (states, feature)}, output_dir=tmp, repo_id=data.repo_id
    )
    # dataset_tools copies the stats of existing features only: the copy's stats are the state's.
    stats_path = tmp / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text())
    stats[OBS_ENV_STATE] = json.loads((data.root / "meta" / "stats.json").read_text())[OBS_STATE]
    stats_path.write_text(json.dumps(stats, indent=4))
    shutil.rmtree(root, ignore_errors=True)
    os.replace(tmp, root)
    return Dataset(root, data.repo_id + "_act", data.summary)


# -------------------------------------------------------------------------------------------- runs
def run_paths(out: Path, run: Run) -> tuple[Path, Path]:
    """(result JSON, run folder)."""
    base = Path(out) / "runs" / run.setting / run.method.name / run.task
    return base / f"seed{run.seed}.json", base / f"seed{run.seed}"


def execute(args, runs: list[Run], train_fn=None) -> list[dict]:
    """Run every cell not done yet (its result JSON is the marker) and return all results, in order.

    train_fn(args, run, run_dir) -> dict overrides the default (cqnas-train / ACT) for a script's needs.
    """
    stop_on_sigterm()
    results = []
    for i, run in enumerate(runs):
        path, run_dir = run_paths(args.out, run)
        kept = run_paths(args.records, run)[0] if getattr(args, "records", None) else None
        tag = f"[{i + 1}/{len(runs)}] {run.setting} / {run.method.name} / {run.task} / seed {run.seed}"
        if kept is not None and kept.exists() and not path.exists():
            write_json(path, json.loads(kept.read_text()))  # finished in an earlier session
        if path.exists():
            results.append(json.loads(path.read_text()))
            print(f"{tag}: done already", flush=True)
            continue
        reused = find_reusable(args, run, run_dir) if train_fn is None else None
        if reused is not None:
            record = {**reused[1], "setting": run.setting, "method": run.method.name,
                      "label": run.method.label, "reused_from": str(reused[0])}  # fmt: skip
            write_json(path, record)
            results.append(record)
            print(f"{tag}: the same run as {reused[0]}", flush=True)
            continue
        print(f"{tag}: running ...", flush=True)
        fn = train_fn or (train_act if run.method.kind == "act" else train_cqnas)
        failed = path.with_name(path.stem + ".failed.txt")
        try:
            record = fn(args, run, run_dir)
        except Exception as err:  # recorded (not fatal to the other runs), retried on the next invocation
            write_text(failed, f"{type(err).__name__}: {err}\n")
            print(f"{tag}: FAILED ({type(err).__name__}: {str(err)[:2000]}); see {failed}", flush=True)
            continue
        failed.unlink(missing_ok=True)
        cell = {"setting": run.setting, "method": run.method.name, "label": run.method.label}
        record = {**cell, "task": run.task, "seed": run.seed, "obs": run.obs, "noise": run.noise, **record}
        write_json(path, record)
        if kept is not None:
            write_json(kept, record)
        results.append(record)
        print(
            f"{tag}: final success {record.get('final_success')} ({record.get('wall_s') or 0:.0f} s)",
            flush=True,
        )
    return results


def run_records(folder: Path):
    """(path, record) of every run JSON under an experiment's <out>/runs/."""
    for path in sorted(Path(folder).glob("runs/*/*/*/seed*.json")):
        yield path, json.loads(path.read_text())


def find_reusable(args, run: Run, run_dir: Path) -> tuple[Path, dict] | None:
    """A finished cqnas-train run in a --reuse_from folder with the same training command as `run`
    (up to --output_dir and flags that only restate a default), e.g. the main comparison's CQN-AS K=4 is
    the backups' one_step and the noise sweep's noisy CQN-AS K=4."""
    if not getattr(args, "reuse_from", None) or run.method.kind != "cqnas":
        return None
    if getattr(args, "_reuse_index", None) is None:
        args._reuse_index = {}
        for folder in args.reuse_from:
            for path, record in run_records(folder):
                tokens = shlex.split(record.get("command") or "")
                if tokens[:1] == ["cqnas-train"] and record.get("wall_s") is not None:
                    args._reuse_index.setdefault(_signature(tokens[1:]), (path, record))
    tokens = cqnas_args(args, run, run_dir, dataset_ref(args, run.task, run.noise, run.obs))
    return args._reuse_index.get(_signature(tokens))


def _canon(value) -> str:
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            pass
    return json.dumps(value, sort_keys=True)


def _signature(tokens: list[str]) -> tuple:
    """cqnas-train flags as a sorted (key, value) tuple, without --output_dir and defaults."""
    import dataclasses

    from cqnas_lerobot.policy.configuration_cqnas import CQNASConfig

    flat = {}
    for tok in tokens:
        key, _, value = tok.removeprefix("--").partition("=")
        if key != "output_dir":
            flat[key] = _canon(value)
    base = {}
    for f in dataclasses.fields(CQNASConfig):
        if f.default is not dataclasses.MISSING:
            base[f"policy.{f.name}"] = _canon(f.default)
    config_path = json.loads(flat.get("config_path", "null"))
    if config_path and Path(config_path).exists():
        base.update(_flatten(json.loads(Path(config_path).read_text())))
    return tuple(sorted((k, v) for k, v in flat.items() if base.get(k) != v))


def _flatten(node: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = _canon(value)
    return out


def cqnas_args(args, run: Run, run_dir: Path, data: Dataset, extra: dict | None = None) -> list[str]:
    """The cqnas-train arguments of a run: config file < CPU size < method < script extras < --set."""
    o = OBSERVATIONS[run.obs]
    options = {
        "dataset.root": data.root, "dataset.repo_id": data.repo_id, "env.task": run.task,
        "offline_steps": args.offline_steps, "online_steps": args.online_steps, "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes, "eval_seed": EVAL_SEED, "video_episodes": 0, "save_freq": 0,
        "num_threads": 1, "seed": run.seed, "output_dir": run_dir,
        **o.train_args, **run.method.overrides, **(extra or {}), **args.set_dict,
    }  # fmt: skip
    return [f"--config_path={ROOT / o.train_config}", *flags(options)]


def train_cqnas(args, run: Run, run_dir: Path, extra: dict | None = None) -> dict:
    """cqnas-train one run (a stale, unfinished run folder is started afresh); read its outputs."""
    data = dataset(args, run.task, run.noise, run.obs)
    train_args = cqnas_args(args, run, run_dir, data, extra)
    wall = None
    if not (run_dir / "summary.json").exists():
        shutil.rmtree(run_dir, ignore_errors=True)
        wall = run_tool("cqnas-train", train_args, run_dir.with_name(run_dir.name + ".log"), args.inprocess)
    record = read_cqnas_run(run_dir)
    if not KEEP_CHECKPOINTS:
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    record.update(
        wall_s=wall,
        command=shlex.join(["cqnas-train", *train_args]),
        dataset=dataset_brief(data),
        launcher="inprocess" if args.inprocess else "subprocess",
    )
    return record


def read_cqnas_run(run_dir: Path) -> dict:
    """The numbers of a finished cqnas-train run folder (summary.json, eval.jsonl, metrics.jsonl)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    evals = read_jsonl(run_dir / "eval.jsonl")
    metrics = read_jsonl(run_dir / "metrics.jsonl")
    offline = [m for m in metrics if m.get("phase") == "offline" and "updates_per_s" in m]
    online = [m for m in metrics if m.get("phase") == "online" and "env_steps_per_s" in m]
    losses = [m for m in metrics if "td_loss" in m]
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
        "curve": [{k: e[k] for k in ("phase", "update", "env_step", "success_rate")} for e in evals],
        "td_loss_first": losses[0]["td_loss"] if losses else None,
        "td_loss_last": losses[-1]["td_loss"] if losses else None,
        "q_mean_last": losses[-1].get("q_mean") if losses else None,
        "final_successes": next((e["successes"] for e in reversed(evals) if e.get("final")), None),
        "run_dir": str(run_dir),
        "policy_dir": summary["policy_dir"],
    }


def dataset_brief(data: Dataset) -> dict:
    s = data.summary
    keys = ("task", "noise", "episodes", "success_rate", "mean_length", "mean_jerk")
    return {"root": str(data.root), **{k: s.get(k) for k in keys}}


# --------------------------------------------------------------------------------------------- ACT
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
        "save_freq": steps,
        "log_freq": max(1, min(50, steps)),
        "env_eval_freq": 0,
        "output_dir": out_dir,
        "seed": run.seed,
        "wandb.enable": False,
        **act,
    }  # num_workers 0: one core; --act_set num_workers=1 loads batches in a second process
    episodes = data.successful_episodes
    out = flags(options)
    if episodes and len(episodes) < len(data.summary.get("per_episode", [])):
        out.insert(2, f"--dataset.episodes=[{','.join(map(str, episodes))}]")  # BC on the successful demos
    return out


def act_eval_args(args, run: Run, policy_dir: Path, out_dir: Path, episode_length: int) -> tuple[list, dict]:
    o = OBSERVATIONS[run.obs]
    env = {"env.type": o.eval_env_type, "env.task": run.task, "env.episode_length": episode_length}
    env.update({f"env.{k}": v for k, v in o.env_args.items()})
    extra_env = {}
    if run.obs == "state":  # the plugin env copies the state into observation.environment_state
        env = {"env.discover_packages_path": ACT_PLUGIN, **env, "env.type": "cqnas_metaworld_envstate"}
        extra_env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    options = {
        "policy.path": policy_dir, "policy.device": "cpu", **env, "eval.n_episodes": args.eval_episodes,
        "eval.batch_size": 1, "eval.use_async_envs": False, "seed": EVAL_SEED, "output_dir": out_dir,
    }  # fmt: skip
    return flags(options), extra_env


def train_act(args, run: Run, run_dir: Path) -> dict:
    """Behaviour cloning with LeRobot's ACT: lerobot-train on the same dataset for as many updates as
    CQN-AS makes (offline_steps + online_steps) at the same samples per update (2 x batch_size: CQN-AS
    samples batch_size from all data + batch_size demos), then lerobot-eval on the same held-out seeds."""
    act_set = parse_overrides(getattr(args, "act_overrides", []))
    act = {**getattr(args, "act_config", {}), **act_set}
    steps = max(1, args.offline_steps + args.online_steps)
    batch = int(act_set.get("batch_size", 2 * int(_train_option(args, run, "batch_size"))))
    act.pop("batch_size", None)
    episode_length = int(_train_option(args, run, "env.episode_length"))
    data = act_dataset(dataset(args, run.task, run.noise, run.obs), run.obs)
    train_dir, eval_dir = run_dir / "train", run_dir / "eval"
    train_args = act_train_args(args, run, data, train_dir, act, steps, batch)
    policy_dir = train_dir / "checkpoints" / "last" / "pretrained_model"
    inproc = args.inprocess
    train_wall = eval_wall = None
    if not (policy_dir / "model.safetensors").exists():
        shutil.rmtree(run_dir, ignore_errors=True)
        train_wall = run_tool("lerobot-train", train_args, run_dir / "train.log", inproc)
    eval_args, eval_env = act_eval_args(args, run, policy_dir, eval_dir, episode_length)
    if not (eval_dir / "eval_info.json").exists():
        shutil.rmtree(eval_dir, ignore_errors=True)
        eval_wall = run_tool("lerobot-eval", eval_args, run_dir / "eval.log", inproc, env=eval_env)
    info = json.loads((eval_dir / "eval_info.json").read_text())
    successes = [bool(s) for task in info.get("per_task", []) for s in task["metrics"].get("successes", [])]
    success = info["overall"]["pc_success"] / 100.0
    updt = _act_update_seconds(run_dir / "train.log")  # in-process (no log): the training wall-clock
    updt = updt or (train_wall / steps if train_wall else None)
    if not KEEP_CHECKPOINTS:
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
        "command": shlex.join(["lerobot-train", *train_args]) + "  &&  "
        + (env_prefix + " " if env_prefix else "") + shlex.join(["lerobot-eval", *eval_args]),
        "run_dir": str(run_dir),
        "policy_dir": str(policy_dir),
        "dataset": dataset_brief(data),
        "launcher": "inprocess" if inproc else "subprocess",
    }  # fmt: skip


def _train_option(args, run: Run, key: str):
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


def _act_update_seconds(log_path: Path) -> float | None:
    """Mean update + data seconds from lerobot-train's log lines (`updt_s:... data_s:...`)."""
    if not Path(log_path).exists():
        return None
    text = Path(log_path).read_text()
    updt = [float(x) for x in re.findall(r"updt_s:([0-9.]+)", text)]
    data = [float(x) for x in re.findall(r"data_s:([0-9.]+)", text)]
    if not updt:
        return None
    return float(np.mean(updt) + (np.mean(data) if data else 0.0))


def add_act_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--act_set", dest="act_overrides", action="append", default=[], metavar="KEY=VALUE",
        help="extra lerobot-train override for ACT, e.g. --act_set policy.dim_model=256 (batch_size too)",
    )  # fmt: skip


# ------------------------------------------------------------------------------- in-process eval
def evaluate_exported(policy_dir: Path, train_config: Path, n_episodes: int, overrides: dict) -> dict:
    """Greedy evaluation of an exported CQN-AS policy with config overrides (e.g. execution mode), on the
    env and held-out seeds its run was evaluated on (cqnas_lerobot.train.evaluate, as lerobot-eval does)."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
    from cqnas_lerobot.envs.vector import make_vector_env
    from cqnas_lerobot.policy import CQNASPolicy
    from cqnas_lerobot.train.evaluate import evaluate
    from cqnas_lerobot.train.rollout import Actor

    cfg = PreTrainedConfig.from_pretrained(policy_dir)
    for key, value in overrides.items():
        setattr(cfg, key, value)
    cfg.__post_init__()  # validate the overridden values
    torch.manual_seed(0)
    policy = CQNASPolicy.from_pretrained(policy_dir, config=cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(policy_dir))
    run_cfg = json.loads(Path(train_config).read_text())
    env_keys = ("task", "episode_length", "obs_type", "state_type", "cameras", "image_size", "pixels_as_dict")
    env_cfg = CQNASMetaWorldEnvConfig(**{k: run_cfg["env"][k] for k in env_keys if k in run_cfg["env"]})
    envs = make_vector_env(1, False, **env_cfg.gym_kwargs)
    try:
        t0 = time.perf_counter()
        result = evaluate(
            Actor(policy, pre, post), envs, n_episodes, int(run_cfg.get("eval_seed", EVAL_SEED))
        )
        result["eval_wall_s"] = time.perf_counter() - t0
    finally:
        envs.close()
    return result


# ------------------------------------------------------------------------------------ statistics
def score_matrix(records: list[dict], key: str) -> np.ndarray:
    """[tasks, seeds] of `key` (tasks stratify the bootstrap); ragged (partial) results: one stratum."""
    by_task: dict[str, list[float]] = {}
    for r in records:
        if r.get(key) is not None:
            by_task.setdefault(r["task"], []).append(float(r[key]))
    if not by_task:
        return np.zeros((0, 0))
    sizes = {len(v) for v in by_task.values()}
    if len(sizes) == 1:
        return np.array(list(by_task.values()))
    return np.array([x for v in by_task.values() for x in v])[None]


def iqm_ci(records: list[dict], key: str) -> tuple[float, float, float]:
    from cqnas_lerobot.stats import stratified_bootstrap_ci

    scores = score_matrix(records, key)
    if scores.size == 0:
        return (math.nan, math.nan, math.nan)
    return stratified_bootstrap_ci(scores)


def iqm_gap_ci(a: list[dict], b: list[dict], key: str = "final_success", seed: int = 0):
    """IQM(a) - IQM(b) with a 95% CI: seeds resampled within tasks, independently for a and b (rliable)."""
    from cqnas_lerobot.stats import iqm_difference_ci

    sa, sb = score_matrix(a, key), score_matrix(b, key)
    if sa.size == 0 or sb.size == 0:
        return (math.nan, math.nan, math.nan)
    return iqm_difference_ci(sa, sb, seed=seed)


def summarize(results: list[dict], group_keys=("setting", "method")) -> list[dict]:
    """One row per group (in first-seen order): IQM final / offline success with 95% CIs, cost."""
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault(tuple(r[k] for k in group_keys), []).append(r)
    rows = []
    for key, recs in groups.items():
        final, offline = iqm_ci(recs, "final_success"), iqm_ci(recs, "offline_success")
        walls = [r["wall_s"] for r in recs if r.get("wall_s") is not None]
        ups = [r["updates_per_s"] for r in recs if r.get("updates_per_s") is not None]
        sps = [r["online_env_steps_per_s"] for r in recs if r.get("online_env_steps_per_s") is not None]
        rows.append({
            **dict(zip(group_keys, key)), "label": recs[0].get("label", recs[0]["method"]),
            "tasks": sorted({r["task"] for r in recs}), "n_seeds": len({r["seed"] for r in recs}),
            "n_runs": len(recs), "iqm_final": final[0], "final_ci": [final[1], final[2]],
            "iqm_offline": offline[0], "offline_ci": [offline[1], offline[2]],
            "mean_final": float(np.mean([r["final_success"] for r in recs])),
            "wall_s_per_run": float(np.mean(walls)) if walls else None,
            "updates_per_s": float(np.mean(ups)) if ups else None,
            "online_env_steps_per_s": float(np.mean(sps)) if sps else None,
            "command": recs[0].get("command"),
        })  # fmt: skip
    return rows


# ------------------------------------------------------------------------------------- reporting
def _fmt(x, digits=2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def markdown_table(rows: list[dict], setting_title: str = "setting") -> str:
    lines = [
        f"| {setting_title} | method | n seeds (runs) | IQM final success [95% CI] | IQM offline success "
        "| wall-clock per run (s) | updates/s (offline) | env steps/s (online) | command |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(
            f"| {r['setting']} | {r['label']} | {r['n_seeds']} ({r['n_runs']}) | {_fmt(r['iqm_final'])} "
            f"[{_fmt(r['final_ci'][0])}, {_fmt(r['final_ci'][1])}] | {_fmt(r['iqm_offline'])} | "
            f"{_fmt(r['wall_s_per_run'], 0)} | {_fmt(r['updates_per_s'], 1)} | "
            f"{_fmt(r['online_env_steps_per_s'], 1)} | [{i}](#commands) |"
        )
    return "\n".join(lines)


def write_report(args, name: str, script: str, title: str, results: list[dict], rows: list[dict],
                 notes: str = "", tables: str | None = None, extra: dict | None = None) -> None:  # fmt: skip
    """<out>/results.json (raw per-seed runs + summary rows) and <out>/summary.md."""
    command = script_command(script, args.argv)
    arguments = {k: v for k, v in vars(args).items() if k != "argv" and not k.startswith("_")}
    write_json(args.out / "results.json", {
        "experiment": name, "command": command, "args": arguments, "runs": results, "summary": rows,
        **(extra or {}),
    })  # fmt: skip
    launch = "in-process (no interpreter start-up)" if args.inprocess else "subprocess per run"
    md = [
        f"# {title}",
        "",
        f"Command: `{command}`",
        "",
        f"Budget per run: {args.offline_steps} offline updates, {args.online_steps} online env steps, "
        f"{args.eval_episodes} evaluation episodes (held-out seeds from {EVAL_SEED}); seeds "
        f"{args.seed_list}; tasks {args.tasks}; datasets of {args.dataset_episodes} episodes; overrides "
        f"{args.set_dict or 'none'}; launcher: {launch}. IQM over all task x seed runs, 95% stratified "
        "bootstrap CI (seeds resampled within tasks, 2000 resamples). Wall-clock: the whole run (start-up, "
        "training, evaluations); updates/s: the offline phase's average from the run's metrics.jsonl.",
        "",
        tables if tables is not None else markdown_table(rows),
        "",
    ]
    if notes:
        md += [notes, ""]
    failed = sorted(Path(args.out).glob("runs/**/*.failed.txt"))
    if failed:
        md += [f"**{len(failed)} run(s) failed** (rerun the command to retry them):", ""]
        md += [f"- `{f}`: {f.read_text().strip().splitlines()[0][:300]}" for f in failed] + [""]
    md += [
        "## Commands",
        "",
        "The first run of each row (the others differ in --seed, --env.task, dataset):",
        "",
    ]
    for i, r in enumerate(rows, 1):
        md.append(f"{i}. `{r['command']}`")
    md += ["", f"Raw per-seed results: `{args.out / 'results.json'}`; plot: `{args.out / (name + '.png')}`."]
    write_text(args.out / "summary.md", "\n".join(md) + "\n")


def plot_bars(rows: list[dict], path: Path, title: str, group_key: str = "setting", ylabel="success rate"):
    """Grouped bars of IQM final success with 95% CI whiskers (offline IQM as a black diamond)."""
    groups = list(dict.fromkeys(r[group_key] for r in rows))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    width = 0.8 / max(1, len(labels))
    fig_width = max(5.0, 1.2 + 1.6 * len(groups) * max(1, len(labels)) * 0.5)
    with figure(path, size=(fig_width, 3.6)) as (_, [ax]):
        for j, label in enumerate(labels):
            xs, ys, lo, hi, off = [], [], [], [], []
            for g_i, g in enumerate(groups):
                r = next((r for r in rows if r[group_key] == g and r["label"] == label), None)
                if r is None:
                    continue
                xs.append(g_i - 0.4 + width * (j + 0.5))
                ys.append(np.nan_to_num(r["iqm_final"]))
                lo.append(max(0.0, ys[-1] - np.nan_to_num(r["final_ci"][0], nan=ys[-1])))
                hi.append(max(0.0, np.nan_to_num(r["final_ci"][1], nan=ys[-1]) - ys[-1]))
                off.append(r["iqm_offline"])
            ax.bar(xs, ys, width * 0.9, yerr=[lo, hi], capsize=3, label=label, ecolor="0.3")
            off = [np.nan if o is None else o for o in off]
            ax.scatter(
                xs, off, marker="D", s=16, color="black", zorder=3, label="offline IQM" if j == 0 else None
            )
        ax.set_xticks(range(len(groups)), groups)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"IQM {ylabel}")
        ax.set_title(title + "  (bars: final IQM, 95% CI)", fontsize=9)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))


@contextlib.contextmanager
def figure(path: Path, ncols: int = 1, size=(5.0, 3.6)):
    """A matplotlib figure saved atomically to path on exit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(size[0] * ncols, size[1]), squeeze=False)
    yield fig, list(axes[0])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
