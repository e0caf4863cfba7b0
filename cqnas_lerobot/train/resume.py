"""What `--resume=true` may do with a run's last checkpoint, decided before any work.

A checkpoint's counters say how far each phase got: the offline phase ended at the update of its final
evaluation; online env steps are counted in `env_step`. A budget at or above those continues (a finished
phase whose budget grew is reopened, its final evaluation kept as an ordinary one); a budget below them is
refused, so train_config.json never claims a budget the run did not run.
"""

from __future__ import annotations

from pathlib import Path

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt


def final_eval(state: dict, phase: str) -> dict | None:
    return next((e for e in state["evals"] if e["phase"] == phase and e.get("final")), None)


def check_resume(cfg) -> None:
    """Refuse (one line, UserError) a resume without a checkpoint or with a budget the checkpoint has passed."""
    out = Path(cfg.output_dir)
    last = ckpt.latest_checkpoint(out)
    if last is None:
        if cfg.allow_fresh_start:
            return
        raise UserError(
            f"--resume=true but {out / 'checkpoints'} holds no checkpoint (wrong --output_dir, or the run "
            f"stopped before its first save): check --output_dir / --config_path, or add "
            f"--allow_fresh_start=true to start this run from scratch in {out}"
        )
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
