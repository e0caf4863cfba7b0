"""The paper reviewers' open questions at the campaign's budget, read from committed run records (nothing is
trained here): TD backups, execution modes, demo noise, and the drawer-open cell.

    .venv/bin/python experiments/reviewers_questions.py      # writes results/campaign/reviewers.md

Every run is the campaign's recipe and budget (experiments/campaign.py: 300 offline updates + 10k online env
steps at utd 0.5, 20 held-out evaluation episodes every 1k steps, 5 seeds); a group with fewer than SEEDS
records says how many it has. Per group: IQM final success [95% stratified bootstrap CI]; per comparison: the
IQM difference [95% CI] and the probability of improvement (rliable's statistics; the intervals enumerate all
n^n bootstrap resamples for up to 5 seeds, experiments/common/stats.py); two execution modes of the same runs:
the paired IQM difference and how many runs each mode won. The runs themselves:
experiments/campaign.py (`--noises clean`; every execution mode by default) and experiments/backups.py
(results/campaign/README.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cqnas_lerobot.analysis.campaign_records import read_records
from experiments import campaign
from experiments.common.modes import ACT_MODES, CQNAS_MODES, default_mode, modes_of
from experiments.common.report import write_up_main
from experiments.common.stats import (
    improvement_interval,
    iqm_difference_interval,
    iqm_interval,
    paired_difference_interval,
)

SEEDS = campaign.SEEDS  # a group short of these says so
CLAIM_TASKS = campaign.TASKS  # the claim's cells
NOISE_AXIS = ["clean", "noisy", "very_noisy"]  # push-v3: the same three methods at each level
NOISE_METHODS = {"cqnas_k4": "CQN-AS K=4", "cqn": "CQN", "act": "ACT (BC, LeRobot)"}
MODE_METHODS = {"cqnas_k4": "CQN-AS K=4", "cqnas_k16": "CQN-AS K=16", "act": "ACT (BC, LeRobot)"}


def records(folder: Path) -> list[dict]:
    return [record for _, record in read_records(folder)]


def _fmt(ci) -> str:
    return f"{ci[0]:.2f} [{ci[1]:.2f}, {ci[2]:.2f}]"


def _diff(a: np.ndarray, b: np.ndarray) -> str:
    """Two groups of runs compared only at SEEDS + SEEDS: a group short of its seeds (e.g. drawer-open's ACT,
    1 of 5) is shown with its own IQM, not set against a full one."""
    if not (len(a) and len(b)):
        return "-"
    if min(len(a), len(b)) < SEEDS:
        return f"not compared: {len(a)} + {len(b)} seeds (needs {SEEDS} + {SEEDS})"
    d, p = iqm_difference_interval(a, b), improvement_interval(a, b)
    return f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}], P {p[0]:.2f}"


def _paired_diff(a: np.ndarray, b: np.ndarray) -> str:
    """Two modes of the same policies: resampled together, so the seed-to-seed spread they share cancels."""
    d = paired_difference_interval(a, b)
    return f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}], higher in {(a > b).sum()} / lower in {(a < b).sum()}"


def _group_row(name: str, scores: np.ndarray, vs: str | None) -> str:
    """| name | seeds | IQM [CI] | vs: its comparison (_diff, _paired_diff; None: this row is the reference) |"""
    n = f"{len(scores)}" + ("" if len(scores) >= SEEDS else f" of {SEEDS}")
    iqm = _fmt(iqm_interval(scores)) if len(scores) else "not run"
    return f"| {name} | {n} | {iqm} | {vs or 'reference'} |"


def backups_section(root: Path) -> list[str]:
    lines = ["## 1. TD backups (CQN-AS K=4, noisy demos)", ""]
    for task in CLAIM_TASKS:
        groups = {  # the 3-step cell is the campaign's K=4: the same resolved config
            "one-step": root / f"campaign_backups/runs/K=4/one_step/{task}",
            "3-step (the recipe; the campaign's K=4)": root / f"campaign/noisy/runs/state/cqnas_k4/{task}",
            "chunked (the sum over the K=4 steps)": root / f"campaign_backups/runs/K=4/chunked/{task}",
        }
        scores = {k: np.array([r["final_success"] for r in records(v)]) for k, v in groups.items()}
        reference = scores["3-step (the recipe; the campaign's K=4)"]
        lines += [f"{task}:", "", "| backup | seeds | IQM final success [95% CI] | this - 3-step [95% CI], P(this > 3-step) |",
                  "| --- | --- | --- | --- |"]  # fmt: skip
        lines += [
            _group_row(k, s, None if s is reference else _diff(s, reference)) for k, s in scores.items()
        ]
        lines.append("")
    return lines


def modes_section(root: Path) -> list[str]:
    lines = ["## 2. Execution modes (each run's final policy, the same 20 held-out start states)", "",
             "Per mode, IQM over the seeds with per-mode results; the last column: that mode - the trained one "
             "(temporal ensemble m = 0.01; ACT: its 16-step ensemble).", ""]  # fmt: skip
    for noise in ("noisy", "very_noisy"):
        for task in CLAIM_TASKS:
            lines += [f"{task}, {noise}:", "", "| method | mode | seeds | IQM final success [95% CI] | this - trained mode [95% CI, paired], runs |",
                      "| --- | --- | --- | --- | --- |"]  # fmt: skip
            for method, label in MODE_METHODS.items():
                runs = [modes_of(r) for r in records(root / f"campaign/{noise}/runs/state/{method}/{task}")]
                runs = [m for m in runs if m]
                modes = ACT_MODES if method == "act" else CQNAS_MODES
                if not runs:
                    lines.append(f"| {label} | every mode | 0 of {SEEDS} | no per-mode results yet | |")
                    continue
                trained = np.array([m[default_mode(method)]["success"] for m in runs])
                for mode in modes:
                    s = np.array([m[mode]["success"] for m in runs])
                    vs = None if mode == default_mode(method) else _paired_diff(s, trained)
                    lines.append(_group_row(f"{label} | {mode}", s, vs))
            lines.append("")
    return lines


def _cell_section(title: str, root: Path, noises: list[str], task: str) -> list[str]:
    lines = [title, "", "| demos | method | seeds | IQM final success [95% CI] | CQN-AS K=4 - this [95% CI], P |",
             "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for noise in noises:
        by = {m: np.array([r["final_success"] for r in records(root / f"campaign/{noise}/runs/state/{m}/{task}")])
              for m in NOISE_METHODS}  # fmt: skip
        for method, label in NOISE_METHODS.items():
            vs = None if method == "cqnas_k4" else _diff(by["cqnas_k4"], by[method])  # the column: K=4 - this
            lines.append(_group_row(f"{noise} | {label}", by[method], vs))
    return lines + [""]


def report(root: Path) -> list[str]:
    return [
        "# The reviewers' questions at the campaign's budget",
        "",
        f"Generated by `experiments/reviewers_questions.py` from the records under {root.name}/ (what each "
        "answer is: [README.md](README.md#the-reviewers-questions-at-this-budget)).",
        "",
        *backups_section(root),
        *modes_section(root),
        *_cell_section("## 3. Demo noise (push-v3)", root, NOISE_AXIS, "push-v3"),
        *_cell_section("## 4. drawer-open-v3, very_noisy demos", root, ["very_noisy"], "drawer-open-v3"),
    ]


def main(argv: list[str] | None = None) -> list[str]:
    return write_up_main(report, "results/campaign/reviewers.md", __doc__, argv)


if __name__ == "__main__":
    main()
