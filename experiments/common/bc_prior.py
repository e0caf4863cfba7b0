"""A CQN-AS run with a BC prior: LeRobot's ACT of the same (task, noise, seed) cell proposes action sequences
that the critic scores against its own (cqnas-train --policy.bc_policy_path). The ACT is the campaign's
(its run folder beside this run's, trained by the ACT settings if it is not there yet; or, with --act_from, the
finished one of another experiment, e.g. a longer online budget starting from the same ACTs); its training
counts in this run's wall-clock."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from filelock import FileLock

from experiments.common.act import checkpoint_step, train_act
from experiments.common.cqnas import train_cqnas
from experiments.common.files import relative_paths
from experiments.common.spec import Method, Run, run_paths

ACT_METHOD = Method("act", "ACT (BC, LeRobot)", kind="act")  # the campaign's ACT cell: same folder, reused
# A state-only ACT reads the state twice (observation.environment_state too, see experiments/baselines/act_state_env).
STATE_ALIASES = "[observation.environment_state=observation.state]"


def act_run_dir(args, run: Run) -> Path:
    """The ACT cell's folder: beside this run's, or under the --act_from experiment's --out."""
    out = getattr(args, "act_from", None) or args.out
    return run_paths(out, dataclasses.replace(run, method=ACT_METHOD))[1]


def finished_act_updates(act_dir: Path) -> int | None:
    """The updates a finished ACT was trained for (lerobot-train reached its --steps and lerobot-eval ran);
    None where it has not finished."""
    last = act_dir / "train" / "checkpoints" / "last"
    config = last / "pretrained_model" / "train_config.json"
    if not config.exists() or not (act_dir / "eval" / "eval_info.json").exists():
        return None
    steps = json.loads(config.read_text())["steps"]
    return steps if (checkpoint_step(last) or 0) >= steps else None


def check_act_from(args, runs: list[Run]) -> None:
    """--act_from: every BC-prior run's ACT is there and finished, and no ACT is trained here; one line each."""
    if not getattr(args, "act_from", None):
        return
    for run in runs:
        if run.method.kind == "act":
            raise SystemExit(f"--act_from {args.act_from}: the ACTs are that experiment's, not trained here; "
                             f"drop {run.method.name!r} from --methods")  # fmt: skip
        if run.method.kind == "act_prior" and finished_act_updates(act_run_dir(args, run)) is None:
            raise SystemExit(f"--act_from {args.act_from}: no finished ACT for {run.task} / {run.noise} / seed "
                             f"{run.seed} at {act_run_dir(args, run)}; run that experiment's `act` first")  # fmt: skip


def train_with_act_prior(args, run: Run, run_dir: Path) -> dict:
    act_dir = act_run_dir(args, run)
    # another experiment's ACT is used as it finished (its own update count), never trained further
    steps = finished_act_updates(act_dir) if getattr(args, "act_from", None) else None
    # The ACT cell's own launch may be training it right now: wait for it instead of resuming it twice.
    with FileLock(f"{act_dir}.lock"):
        act = train_act(args, dataclasses.replace(run, method=ACT_METHOD), act_dir, steps=steps)
    extra = {"policy.bc_policy_path": act["policy_dir"]}
    if run.obs == "state":
        extra["policy.bc_input_aliases"] = STATE_ALIASES
    record = train_cqnas(args, run, run_dir, extra)
    critic_wall, act_wall = record["wall_s"], act["train_wall_s"]
    return {
        **record,
        "wall_s": None if critic_wall is None or act_wall is None else critic_wall + act_wall,
        "critic_wall_s": critic_wall,
        "act_train_wall_s": act_wall,
        "act_success": act["final_success"],
        # the ACT this run started from, episode by episode on the same start states (its lerobot-eval in
        # act_dir/eval), so that "hybrid - ACT" pairs with this very ACT, not the cell's ACT record (which may
        # hold a training of the same seed on another CPU)
        "act_successes": act["final_successes"],
        "act_dir": relative_paths(str(act_dir)),
        "act_command": act["command"],
    }
