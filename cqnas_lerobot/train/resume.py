"""What `--resume=true` may do with a run folder, decided before any work, and what it moves aside.

Resume continues from the newest checkpoint that loads completely (checkpoint.newest_usable): a newer one that
does not (a truncated file, a copy cut short) is named with the reason and, once the restore has succeeded,
moved to <run>/damaged_checkpoints/. A checkpoint's counters say how far each phase got: the offline phase
ended at the update of its final evaluation; online env steps are counted in `env_step`. A budget at or above
those continues (a finished phase whose budget grew is reopened, its final evaluation kept as an ordinary
one); a budget below them is refused, so train_config.json never claims a budget the run did not run.
`--allow_fresh_start=true` without a usable checkpoint starts from scratch and deletes nothing: what an
earlier run left is moved to <run>/before_fresh_start_<time>/.
"""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import checkpoint_legacy as legacy

DAMAGED_DIR = "damaged_checkpoints"
# What cqnas-train writes in a run folder (train_config.json is config.TRAIN_CONFIG_NAME): a fresh start
# moves these aside; anything else (the run's lock, the user's own files) stays.
RUN_OUTPUTS = (
    "checkpoints", "policy", "metrics.jsonl", "eval.jsonl", "learning_curve.png", "summary.json", "videos",
    "tensorboard", "wandb", "train_config.json", DAMAGED_DIR,
)  # fmt: skip


def skipped_text(skipped: list[tuple[str, str]]) -> str:
    return "; ".join(f"{name}: {reason}" for name, reason in skipped)


def final_eval(state: dict, phase: str) -> dict | None:
    return next((e for e in state["evals"] if e["phase"] == phase and e.get("final")), None)


def check_resume(cfg) -> None:
    """Refuse (one line, UserError) a resume without a checkpoint or with a budget the checkpoint has passed."""
    out = Path(cfg.output_dir)
    last, skipped = ckpt.newest_usable(out)
    if last is None:
        if cfg.allow_fresh_start:
            return
        if skipped:
            raise UserError(
                f"--resume=true but no checkpoint in {out / 'checkpoints'} loads completely "
                f"({skipped_text(skipped)}): add --allow_fresh_start=true to start this run from scratch "
                f"(the damaged checkpoints and the rest of the earlier run are moved aside, not deleted)"
            )
        raise UserError(
            f"--resume=true but {out / 'checkpoints'} holds no checkpoint (wrong --output_dir, or the run "
            f"stopped before its first save): check --output_dir / --config_path, or add "
            f"--allow_fresh_start=true to start this run from scratch in {out}"
        )
    if ckpt.is_legacy(last):
        if not cfg.trust_checkpoint:
            raise UserError(legacy.refusal(last))
        s = legacy.read_legacy(last)["state"]  # read without running code; converted when the run starts
    else:
        s = ckpt.load_counters(last)
    offline = final_eval(s, "offline")
    offline_updates = offline["update"] if offline else s["update"]
    if cfg.offline_steps < offline_updates:
        raise UserError(
            f"--offline_steps={cfg.offline_steps} is below the {offline_updates} offline updates in "
            f"{last.name}: pass --offline_steps={offline_updates} (or more, before the online phase began)"
        )
    if offline and cfg.offline_steps > offline_updates and s["env_step"] > 0:
        raise UserError(
            f"--offline_steps={cfg.offline_steps}: the offline phase of this run ended at {offline_updates} "
            f"updates and the online phase has begun ({s['env_step']} env steps), so it cannot be extended: "
            f"pass --offline_steps={offline_updates} (or start a new run from the export with --policy.path)"
        )
    if s["env_step"] > cfg.online_steps + cfg.n_envs - 1:  # n envs step together: up to n - 1 past
        raise UserError(
            f"--online_steps={cfg.online_steps} is below the {s['env_step']} online env steps in {last.name}: "
            f"pass --online_steps={s['env_step']} or more"
        )


def reopen_phases(state: dict, cfg) -> list[str]:
    """After a restore: a finished phase whose budget grew runs on; its final evaluation becomes an ordinary
    one (the phase ends with a new final evaluation). Returns the reopened phases."""
    reopened = []
    offline, online = final_eval(state, "offline"), final_eval(state, "online")
    if offline and state["env_step"] == 0 and state["update"] < cfg.offline_steps:
        offline["final"] = False
        reopened.append("offline")
    if online and state["env_step"] < cfg.online_steps:
        online["final"] = False
        reopened.append("online")
    return reopened


def _free_name(path: Path) -> Path:
    candidate, n = path, 1
    while candidate.exists():
        candidate, n = path.with_name(f"{path.name}.{n}"), n + 1
    return candidate


def move_damaged_aside(run_dir: Path, skipped: list[tuple[str, str]], restored: Path) -> Path | None:
    """After a restore: the newer checkpoints that did not load go to <run>/damaged_checkpoints/ (kept to be
    looked at; out of the way of resume, pruning and the tags the run writes next). Returns that folder."""
    if not skipped:
        return None
    root, aside = Path(run_dir) / "checkpoints", Path(run_dir) / DAMAGED_DIR
    aside.mkdir(exist_ok=True)
    for name, _ in skipped:
        os.replace(root / name, _free_name(aside / name))
    if (root / "last").resolve() != restored.resolve():
        ckpt.point_last_at(root, restored.name)
    return aside


def move_earlier_run_aside(run_dir: Path) -> tuple[Path, list[str]] | None:
    """A fresh start in a folder an earlier run wrote: its outputs go to <run>/before_fresh_start_<time>/.
    Returns (that folder, the names moved), or None when there was nothing to move."""
    run_dir = Path(run_dir)
    present = [name for name in RUN_OUTPUTS if (run_dir / name).exists() or (run_dir / name).is_symlink()]
    if not present:
        return None
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    aside = _free_name(run_dir / f"before_fresh_start_{stamp}")
    aside.mkdir()
    for name in present:
        os.replace(run_dir / name, aside / name)
    return aside, present
