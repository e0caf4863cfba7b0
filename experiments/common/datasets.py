"""The cached demonstration datasets: generated once per (observation, task, noise) with cqnas-datagen."""

from __future__ import annotations

import json
import os
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from filelock import FileLock

from experiments.common import launch
from experiments.common.cli import flags
from experiments.common.files import write_json
from experiments.common.spec import OBSERVATIONS, ROOT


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
    cache.mkdir(parents=True, exist_ok=True)
    # Two launches at once (one per core) share the cache: the second waits for the first's generation
    # instead of deleting its half-written copy.
    with FileLock(cache / f".{name}.lock"):
        return _cached_or_generated(args, task, noise, o, cache, name)


def _cached_or_generated(args, task: str, noise: str, o, cache: Path, name: str) -> Dataset:
    root, summary_path = cache / name, cache / f"{name}.json"
    if summary_path.exists() and (root / "meta" / "info.json").exists():
        return Dataset(root, f"local/{name}", json.loads(summary_path.read_text()))
    tmp = cache / f".tmp-{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.rmtree(root, ignore_errors=True)
    tmp_summary = cache / f".tmp-{name}.json"
    gen_args = [
        f"--config_path={ROOT / o.datagen_config}", f"--task={task}", f"--noise={noise}",
        f"--num_episodes={args.dataset_episodes}", f"--dataset.root={tmp}", f"--dataset.repo_id=local/{name}",
        f"--summary_path={tmp_summary}", *flags(o.datagen_args),
    ]  # fmt: skip
    print(f"[data] {name}: cqnas-datagen ...", flush=True)
    launch.run_tool("cqnas-datagen", gen_args, cache / f"{name}.log", args.inprocess)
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
    with FileLock(root.with_name(f".{root.name}.lock")):  # as in dataset(): parallel ACT launches share it
        if not (root / "meta" / "stats.json").exists():
            _write_act_copy(data, root)
    return Dataset(root, data.repo_id + "_act", data.summary)


def _write_act_copy(data: Dataset, root: Path) -> None:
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


def dataset_brief(data: Dataset) -> dict:
    s = data.summary
    keys = ("task", "noise", "episodes", "success_rate", "mean_length", "mean_jerk")
    return {"root": str(data.root), **{k: s.get(k) for k in keys}}
