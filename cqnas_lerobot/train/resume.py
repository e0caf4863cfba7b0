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
import json
import os
import sys
from pathlib import Path

import draccus

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train.config_file import TRAIN_CONFIG_NAME
from cqnas_lerobot.train.export import repair_export
from cqnas_lerobot.train.run_state import RunState

DAMAGED_DIR = "damaged_checkpoints"
# What cqnas-train writes in a run folder (train_config.json is config.TRAIN_CONFIG_NAME): a fresh start
# moves these aside; anything else (the run's lock, the user's own files) stays.
RUN_OUTPUTS = (
    "checkpoints", "policy", "metrics.jsonl", "eval.jsonl", "learning_curve.png", "summary.json", "videos",
    "tensorboard", "wandb", "train_config.json", DAMAGED_DIR,
)  # fmt: skip


def skipped_text(skipped: list[tuple[str, str]]) -> str:
    return "; ".join(f"{name}: {reason}" for name, reason in skipped)


# The policy options that shape the weights or what they mean: a resume must keep the checkpoint's values
# (else load_state_dict fails after the whole setup, or loads weights whose outputs mean something else).
ARCHITECTURE = (
    "frame_stack", "action_sequence", "levels", "bins", "atoms", "v_min", "v_max", "use_distributional",
    "use_dueling", "feature_dim", "hidden_dim", "image_mlp_layers", "image_size", "critic",
)  # fmt: skip
# The dataset options that change which frames the replay holds or how they are labelled: a resume that
# changed them would go on training on other data while train_config.json recorded the new one for the run.
DATA_OPTIONS = (
    "episodes", "camera_keys", "state_key", "action_key", "reward_key", "success_key", "success_from",
    "success_episodes", "success_threshold", "reward_from", "action_margin", "rescale_actions", "image_size",
)  # fmt: skip


def _canonical(value) -> str:
    """JSON text with every number as a float (a recorded 32 and a parsed 32.0 are the same value)."""
    return json.dumps(json.loads(json.dumps(value, default=str), parse_int=float), sort_keys=True)


def _same(a, b) -> bool:
    return _canonical(a) == _canonical(b)


def _flag(prefix: str, name: str, value) -> str:
    return f"--{prefix}.{name}={json.dumps(value, default=str).replace(' ', '')}"


def architecture_changes(checkpoint: Path, policy_cfg) -> list[tuple[str, object, object]]:
    """(field, the checkpoint's value, the requested one) for each architecture option that differs."""
    config = checkpoint / ckpt.PRETRAINED_DIR / "config.json"
    try:
        saved = json.loads(config.read_text())
    except (OSError, ValueError):
        return []  # the restore names an unreadable checkpoint itself
    requested = draccus.encode(policy_cfg)
    return [
        (k, saved[k], requested.get(k))
        for k in ARCHITECTURE
        if k in saved and not _same(saved[k], requested.get(k))
    ]


def data_changes(run_dir: Path, dataset_cfg) -> list[tuple[str, object, object]]:
    """(field, the recorded value, the requested one) for each data-changing dataset option that differs
    from the run's train_config.json (nothing when it cannot be read: the checkpoint decides then)."""
    try:
        recorded = json.loads((Path(run_dir) / TRAIN_CONFIG_NAME).read_text()).get("dataset") or {}
    except (OSError, ValueError, AttributeError):
        return []
    requested = draccus.encode(dataset_cfg)
    return [
        (k, recorded[k], requested.get(k))
        for k in DATA_OPTIONS
        if k in recorded and not _same(recorded[k], requested.get(k))
    ]


def refuse_changes(changes: list[tuple[str, object, object]], section: str, where: str, fix: str) -> None:
    """One line for the `--<section>.<field>` flags a resume asked for that differ from the run's values
    (`where` names the run's values as {has})."""
    if changes:
        asked = ", ".join(_flag(section, k, new) for k, _, new in changes)
        has = ", ".join(_flag(section, k, old) for k, old, _ in changes)
        raise UserError(f"--resume=true with {asked}, but {where.replace('{has}', has)}: {fix}")


def check_same_run(cfg, last: Path) -> None:
    """A resume continues the run it finds: the same network (the checkpoint's config.json, compared before
    any weight is read) and the same data (the run's train_config.json)."""
    out = Path(cfg.output_dir)
    refuse_changes(
        architecture_changes(last, cfg.policy), "policy",
        f"checkpoint {last.name} holds a network built with {{has}} ({last / ckpt.PRETRAINED_DIR / 'config.json'})",
        f"resume with the run's values (drop those flags), or start a new run in another --output_dir (from this "
        f"one's export: --policy.path={out / 'policy'})",
    )  # fmt: skip
    refuse_changes(
        data_changes(out, cfg.dataset), "dataset",
        f"the run was trained with {{has}} ({out / TRAIN_CONFIG_NAME})",
        f"a resume goes on with the same demonstrations; resume with the run's values (drop those flags), or "
        f"train on the new selection in another --output_dir (from this run's export: --policy.path="
        f"{out / 'policy'})",
    )  # fmt: skip


def repair_run_folder(out: Path, prog: str = "cqnas-train") -> None:
    """What a kill during the export left is put right, and said (export.repair_export)."""
    for line in repair_export(Path(out) / "policy"):
        print(f"{prog}: {line}", file=sys.stderr, flush=True)


def check_resume(cfg) -> None:
    """Refuse (one line, UserError) a resume without a checkpoint, with a budget the checkpoint has passed,
    or with another network or dataset selection than the run's. A kill during the export is repaired first."""
    out = Path(cfg.output_dir)
    repair_run_folder(out)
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
    check_same_run(cfg, last)
    if ckpt.is_legacy(last):
        raise UserError(ckpt.legacy_refusal(last))
    s = RunState()
    s.load_state_dict(ckpt.read_run_state(last))
    offline = s.final_eval("offline")
    offline_updates = offline["update"] if offline else s.update
    if cfg.offline_steps < offline_updates:
        raise UserError(
            f"--offline_steps={cfg.offline_steps} is below the {offline_updates} offline updates in "
            f"{last.name}: pass --offline_steps={offline_updates} (or more, before the online phase began)"
        )
    if offline and cfg.offline_steps > offline_updates and s.env_step > 0:
        raise UserError(
            f"--offline_steps={cfg.offline_steps}: the offline phase of this run ended at {offline_updates} "
            f"updates and the online phase has begun ({s.env_step} env steps), so it cannot be extended: "
            f"pass --offline_steps={offline_updates} (or start a new run from the export with --policy.path)"
        )
    if s.env_step > cfg.online_steps + cfg.n_envs - 1:  # n envs step together: up to n - 1 past
        raise UserError(
            f"--online_steps={cfg.online_steps} is below the {s.env_step} online env steps in {last.name}: "
            f"pass --online_steps={s.env_step} or more"
        )


def reopen_phases(state: RunState, cfg) -> list[str]:
    """After a restore: a finished phase whose budget grew runs on; its final evaluation becomes an ordinary
    one (the phase ends with a new final evaluation). Returns the reopened phases."""
    reopened = []
    offline, online = state.final_eval("offline"), state.final_eval("online")
    if offline and state.env_step == 0 and state.update < cfg.offline_steps:
        offline["final"] = False
        reopened.append("offline")
    if online and state.env_step < cfg.online_steps:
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
