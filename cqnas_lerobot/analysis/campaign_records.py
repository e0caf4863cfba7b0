"""The campaign's committed run records as tables: what a fresh clone can analyse without any run folder.

experiments/campaign.py writes one small JSON per finished run under
`results/campaign/<noise>/runs/<obs>/<method>/<task>/seed<N>.json` (final success, the learning curve, the
online episodes it solved, wall-clock, the exact command).

    runs = load_records("results/campaign")     # one row per run
    curves = record_curves(runs)                # one row per (run, evaluation)
    modes = record_modes(runs)                  # one row per (run, execution mode)
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

COLUMNS = ["noise", "task", "method", "label", "seed", "offline_success", "final_success", "updates",
           "env_steps", "online_episodes", "online_successes", "wall_s"]  # fmt: skip


def read_records(folder: str | Path, pattern: str = "seed*.json") -> list[tuple[Path, dict]]:
    """(path, record) of every run record under `folder` matching the glob `pattern`, in path order: the one
    reader of committed records (the notebook's tables, experiments/' reports and comparisons)."""
    return [(path, json.loads(path.read_text())) for path in sorted(Path(folder).glob(pattern))]


def load_records(root: str | Path) -> pd.DataFrame:
    """Every `seed<N>.json` under root/<noise>/runs/, one row each, sorted; `online_solved` is the share of
    its own online episodes a run solved (NaN for offline-only methods such as ACT)."""
    rows = []
    for path, record in read_records(root, "*/runs/*/*/*/seed*.json"):
        rows.append({**{k: record.get(k) for k in COLUMNS}, "curve": record.get("curve") or [],
                     "modes": record.get("modes") or {}, "path": path})  # fmt: skip
    runs = pd.DataFrame(rows, columns=[*COLUMNS, "curve", "modes", "path"])
    episodes = pd.to_numeric(runs["online_episodes"], errors="coerce")
    runs["online_solved"] = pd.to_numeric(runs["online_successes"], errors="coerce") / episodes.where(
        episodes > 0
    )
    return runs.sort_values(["noise", "task", "method", "seed"], ignore_index=True)


def record_curves(runs: pd.DataFrame) -> pd.DataFrame:
    """The evaluations along each run (offline end, then every eval_freq env steps); an offline-only method
    has none and is left out (plot it as a level: its final_success)."""
    rows = [
        {
            "noise": r.noise,
            "task": r.task,
            "label": r.label,
            "seed": r.seed,
            "phase": e["phase"],
            "env_step": e["env_step"],
            "success": e["success_rate"],
        }  # fmt: skip
        for r in runs.itertuples()
        for e in offline_end_then_online(r.curve)
    ]
    return pd.DataFrame(rows, columns=["noise", "task", "label", "seed", "phase", "env_step", "success"])


def record_modes(runs: pd.DataFrame) -> pd.DataFrame:
    """Each run's final policy in every execution mode it was evaluated in (campaign.py, on the run's own
    held-out start states), one row per (run, mode); runs without per-mode results are left out (a K=1 run's
    modes all run the same actions: its final_success is every mode's)."""
    rows = [
        {
            "noise": r.noise,
            "task": r.task,
            "label": r.label,
            "seed": r.seed,
            "mode": mode,
            "success": m["success"],
        }
        for r in runs.itertuples()
        for mode, m in r.modes.items()
    ]
    return pd.DataFrame(rows, columns=["noise", "task", "label", "seed", "mode", "success"])


def offline_end_then_online(curve: list[dict]) -> list[dict]:
    """An offline phase longer than eval_freq is evaluated more than once, all at env step 0: keep its last
    evaluation (the policy the online phase starts from), then the online ones. experiments/campaign.py's
    curves use it too."""
    offline = [e for e in curve if e["phase"] == "offline"]
    return ([max(offline, key=lambda e: e["update"])] if offline else []) + [
        e for e in curve if e["phase"] != "offline"
    ]
