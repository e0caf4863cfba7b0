"""Run bookkeeping: which cells are done (their JSON is the marker), running the rest, reusing equal runs."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from filelock import FileLock, Timeout

from cqnas_lerobot.analysis.campaign_records import read_records
from experiments.common.act import checkpoint_step, train_act
from experiments.common.bc_prior import train_with_act_prior
from experiments.common.cqnas import cqnas_args, train_cqnas
from experiments.common.datasets import dataset_ref
from experiments.common.files import relative_paths, resolve, write_record, write_text
from experiments.common.launch import counted_wall, stop_on_sigterm
from experiments.common.modes import default_mode, evaluate_modes
from experiments.common.spec import VALIDATION_SEED, Run, run_paths

__all__ = ["execute", "find_reusable", "run_paths", "run_records", "work_owed"]  # run_paths: from spec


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
            write_record(path, json.loads(kept.read_text()))  # finished by an earlier launch
        if path.exists():
            record = json.loads(path.read_text())
            if _modes_owed(args, run, record):  # finished before --eval_modes: its policy is still on disk
                record = relative_paths(_with_modes(args, run, record, run_dir))
                for where in filter(None, (path, kept)):
                    write_record(where, record)
                print(f"{tag}: execution modes evaluated", flush=True)
            if not _rerun_owed(args, run, record):
                results.append(record)
                print(f"{tag}: done already", flush=True)
                continue
            earlier = record  # its policy is gone: trained again below, for its execution modes
            path.unlink()
            print(f"{tag}: no execution modes and its policy is gone: training it again", flush=True)
        else:
            earlier = None
        reused = find_reusable(args, run, run_dir) if train_fn is None else None
        if reused is not None:
            record = relative_paths({**reused[1], "setting": run.setting, "method": run.method.name,
                                     "label": run.method.label, "reused_from": str(reused[0])})  # fmt: skip
            write_record(path, record)
            results.append(record)
            print(f"{tag}: the same run as {reused[0]}", flush=True)
            continue
        try:  # held until the record is written
            claim = _lock(run_dir).acquire()
        except Timeout:
            print(f"{tag}: skipped, another launch is running it (holds {run_dir}.lock)", flush=True)
            continue
        with claim:
            if path.exists():  # the other launch finished it between our check and the claim
                record = json.loads(path.read_text())
            else:
                record = _train(args, run, run_dir, path, kept, tag, train_fn or _default_train(run), earlier)
        if record is not None:
            results.append(record)
    return results


def work_owed(args, run: Run, record: dict) -> bool:
    """A finished record that a launch still has work on: its execution modes (policy on disk) or, with
    --rerun_for_modes, the run trained again for them (policy gone)."""
    return _modes_owed(args, run, record) or _rerun_owed(args, run, record)


def _modes_owed(args, run: Run, record: dict) -> bool:
    """Per-mode results (or their validation start states) still to evaluate, and the policy is on disk."""
    missing = _modes_missing(args, run, record) or _validation_missing(args, run, record)
    return missing and _policy_on_disk(record)


def _with_modes(args, run: Run, record: dict, run_dir: Path) -> dict:
    """The record with what it lacks of its execution modes evaluated: every mode on its own evaluation
    episodes (`modes`) and on the validation start states (`modes_validation`, where the best mode is chosen)."""
    if "modes" not in record:
        record = _results_of_policy_on_disk(run, {**record, "modes": evaluate_modes(args, run, record, run_dir)},
                                            run_dir)  # fmt: skip
    if "modes_validation" not in record:
        validation = evaluate_modes(args, run, record, run_dir, seed=VALIDATION_SEED)
        record = {**record, "modes_validation": validation, "validation_seed": VALIDATION_SEED}
    return record


def _rerun_owed(args, run: Run, record: dict) -> bool:
    """--rerun_for_modes: a finished run without per-mode results whose policy folder is gone (another
    machine, a fresh clone) is trained again, since a run is deterministic on one machine."""
    return (
        getattr(args, "rerun_for_modes", False)
        and _modes_missing(args, run, record)
        and not _policy_on_disk(record)
    )


def _has_modes(args, run: Run) -> bool:
    """--eval_modes asks for per-mode results and the method has several modes. With one action per sequence
    (CQN, K=1) every mode runs the same actions: the final evaluation is its only mode (modes.modes_of)."""
    return (getattr(args, "eval_modes", False) and run.method.kind in ("cqnas", "act", "act_prior")
            and run.method.overrides.get("policy.action_sequence") != 1)  # fmt: skip


def _modes_missing(args, run: Run, record: dict) -> bool:
    return _has_modes(args, run) and "modes" not in record


def _validation_missing(args, run: Run, record: dict) -> bool:
    """Its modes on the validation start states: evaluated where the policy is on disk (a record from before
    them gets them then); a record without them is never trained again for them (--rerun_for_modes)."""
    return _has_modes(args, run) and "modes_validation" not in record


def _policy_on_disk(record: dict) -> bool:
    """The policy the record measured is still on disk. A lerobot-train checkpoint counts only at the record's
    last update: a training stopped part-way leaves checkpoints/last at an earlier one (train_act resumes it)."""
    folder = resolve(record.get("policy_dir") or "/nonexistent")
    if folder.parent.name == "last" and checkpoint_step(folder.parent) != record.get("updates"):
        return False
    return folder.is_dir()


EARLIER_KEYS = ("offline_success", "final_success", "final_successes", "wall_s", "command", "earlier_run")


def earlier_run(record: dict) -> dict:
    """What a record replaced by a new result of the same run keeps of its old one (`earlier_run`), its own
    earlier_run inside it: a record never loses a result."""
    return {k: record[k] for k in EARLIER_KEYS if k in record}


def _results_of_policy_on_disk(run: Run, record: dict, run_dir: Path | None = None) -> dict:
    """An ACT record whose policy folder holds another policy than the one it measured (trained again for a BC
    prior's run, on a CPU where training came out differently) takes the results of the policy on disk, so
    its modes and its results describe one policy; the earlier results are kept under `earlier_run`. ACT's
    evaluation is deterministic, so its default mode equals its record exactly when the policy is the same.
    Its wall-clock is the training of the policy on disk where its folder counted it, else unknown (None)."""
    default = record["modes"].get(default_mode(run.method.kind))
    if run.method.kind != "act" or default is None or default["successes"] == record.get("final_successes"):
        return record
    success = default["success"]
    walls = None if run_dir is None else Path(run_dir) / "train_wall_s.txt"
    wall = counted_wall(walls) if walls is not None and walls.exists() else None
    return {**record, "earlier_run": earlier_run(record), "offline_success": success, "final_success": success,
            "final_successes": default["successes"], "wall_s": wall, "train_wall_s": wall,
            "eval_wall_s": None, "result_of": "the policy on disk (trained again)"}  # fmt: skip


def _default_train(run: Run):
    return {"act": train_act, "act_prior": train_with_act_prior}.get(run.method.kind, train_cqnas)


def _train(args, run: Run, run_dir: Path, path: Path, kept: Path | None, tag: str, fn,
           earlier: dict | None = None) -> dict | None:  # fmt: skip
    """Train one cell and write its record (out/ and records/); None if it failed (written beside it).
    A run trained again (--rerun_for_modes) keeps the earlier record's results under `earlier_run`."""
    print(f"{tag}: running ...", flush=True)
    failed = path.with_name(path.stem + ".failed.txt")
    try:
        record = fn(args, run, run_dir)
        if _modes_owed(args, run, record):
            record = _with_modes(args, run, record, run_dir)
    except Exception as err:  # recorded (not fatal to the other runs), retried on the next invocation
        write_text(failed, f"{type(err).__name__}: {err}\n")
        print(f"{tag}: FAILED ({type(err).__name__}: {str(err)[:2000]}); see {failed}", flush=True)
        return None
    failed.unlink(missing_ok=True)
    cell = {"setting": run.setting, "method": run.method.name, "label": run.method.label}
    record = {**cell, "task": run.task, "seed": run.seed, "obs": run.obs, "noise": run.noise, **record}
    if earlier is not None:
        record["earlier_run"] = earlier_run(earlier)
    record = relative_paths(record)
    write_record(path, record)
    if kept is not None:
        write_record(kept, record)
    print(
        f"{tag}: final success {record.get('final_success')} ({record.get('wall_s') or 0:.0f} s)", flush=True
    )
    return record


def _lock(run_dir: Path) -> FileLock:
    """The run folder's lock (non-blocking): the same cell launched twice (two terminals, a queue and a hand
    launch) would otherwise resume one checkpoint from two processes and corrupt it."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(f"{run_dir}.lock", timeout=0)


def run_records(folder: Path):
    """(path, record) of every run JSON under an experiment's <out>/runs/."""
    yield from read_records(folder, "runs/*/*/*/seed*.json")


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
    tokens = relative_paths(cqnas_args(args, run, run_dir, dataset_ref(args, run.task, run.noise, run.obs)))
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
    if config_path and resolve(config_path).exists():
        base.update(_flatten(json.loads(resolve(config_path).read_text())))
    return tuple(sorted((k, v) for k, v in flat.items() if base.get(k) != v))


def _flatten(node: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = _canon(value)
    return out
