"""Every execution mode a finished run's policy has, evaluated on the run's own held-out start states
(`modes`) and on as many validation start states (`modes_validation`, seeds spec.VALIDATION_SEED + i), on which
alone the campaign's report chooses each method's best mode: the mode it reports is chosen out of sample.

Only acting changes between modes, so re-evaluating the final policy is cheap next to training it, and one
set of evaluations answers both "which execution is best for CQN-AS" and "is each method compared at its best".
CQN-AS (and CQN-AS with a BC prior, whose choice acts on each planned sequence): temporal ensemble m = 0.01 /
0.1 / 1.0 (the campaign runs m = 0.01), open loop over K, first action. ACT (lerobot-eval flags): its temporal
ensemble (coefficient 0.01 over the 16-step chunk, the campaign's), first action of a fresh chunk every step,
open loop over 4 and 16 steps.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from experiments.common import launch
from experiments.common.act import act_eval_args, train_option
from experiments.common.evaluation import evaluate_exported
from experiments.common.files import resolve
from experiments.common.spec import EVAL_SEED, Run

CQNAS_MODES = {  # folder-safe id -> CQNASConfig overrides
    "te_m0.01": {"execution": "temporal_ensemble", "temporal_ensemble_m": 0.01},
    "te_m0.1": {"execution": "temporal_ensemble", "temporal_ensemble_m": 0.1},
    "te_m1.0": {"execution": "temporal_ensemble", "temporal_ensemble_m": 1.0},
    "open_loop": {"execution": "open_loop"},
    "first_action": {"execution": "first_action"},
}
ACT_MODES = {  # id -> lerobot-eval --policy.* flags
    "ensemble16": {},  # as trained: temporal_ensemble_coeff 0.01, n_action_steps 1
    "first_action": {"policy.temporal_ensemble_coeff": "null", "policy.n_action_steps": 1},
    "open_loop4": {"policy.temporal_ensemble_coeff": "null", "policy.n_action_steps": 4},
    "open_loop16": {"policy.temporal_ensemble_coeff": "null", "policy.n_action_steps": 16},
}
DEFAULT_MODE = {"act": "ensemble16"}  # every other method: te_m0.01


def default_mode(method_kind: str) -> str:
    return DEFAULT_MODE.get(method_kind, "te_m0.01")


def modes_of(record: dict) -> dict:
    """A record's per-mode results. With one action per sequence (K=1: CQN, the K=1 ablation) every mode runs
    the same actions, so the run's final evaluation is its one mode, first_action."""
    if record.get("modes"):
        return record["modes"]
    if record.get("K") == 1 and record.get("final_successes") is not None:
        return {"first_action": {"success": record["final_success"], "successes": record["final_successes"]}}
    return {}


def default_mode_of(record: dict) -> str:
    """The mode the run was trained and evaluated in (a K=1 run's only mode)."""
    modes = modes_of(record)
    if len(modes) == 1:
        return next(iter(modes))
    return default_mode("act" if record["method"] == "act" else "cqnas")


def evaluate_modes(args, run: Run, record: dict, run_dir: Path, seed: int = EVAL_SEED) -> dict:
    """{mode: {"success", "successes"}} of the run's final policy, on args.eval_episodes episodes from `seed`
    (episode i on seed + i): the run's own evaluation seeds by default, spec.VALIDATION_SEED for validation."""
    if run.method.kind == "act":
        folder = run_dir / ("modes" if seed == EVAL_SEED else f"modes_seed{seed}")
        return _act_modes(args, run, record, folder, seed)
    policy_dir = resolve(record["policy_dir"])
    out = {}
    for mode, overrides in CQNAS_MODES.items():
        result = evaluate_exported(
            policy_dir, policy_dir / "train_config.json", args.eval_episodes, overrides, eval_seed=seed
        )
        out[mode] = {"success": result["success_rate"], "successes": result["successes"]}
    return out


def _act_modes(args, run: Run, record: dict, folder: Path, seed: int = EVAL_SEED) -> dict:
    """lerobot-eval in each mode; its --seed is the first episode's (episode i on seed + i)."""
    out, episode_length = {}, int(train_option(args, run, "env.episode_length"))
    for mode, flags in ACT_MODES.items():
        eval_dir = folder / mode
        policy_dir = resolve(record["policy_dir"])
        eval_args, env = act_eval_args(args, run, policy_dir, eval_dir, episode_length, seed=seed)
        eval_args += [f"--{k}={v}" for k, v in flags.items()]
        shutil.rmtree(eval_dir, ignore_errors=True)
        launch.run_tool("lerobot-eval", eval_args, folder / f"{mode}.log", args.inprocess, env=env)
        info = json.loads((eval_dir / "eval_info.json").read_text())
        successes = [bool(s) for t in info.get("per_task", []) for s in t["metrics"].get("successes", [])]
        out[mode] = {"success": info["overall"]["pc_success"] / 100.0, "successes": successes}
    return out
