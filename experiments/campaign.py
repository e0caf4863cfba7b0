"""The claim itself: does online fine-tuning with the action-sequence critic beat behaviour cloning (LeRobot's
ACT) and the CQN baseline on noisy demonstrations? Learning curves on state Meta-World, per (task, noise).

    .venv/bin/python experiments/campaign.py                        # the full campaign (many CPU-days)
    .venv/bin/python experiments/campaign.py --seeds 2 --online_steps 2000 --tasks push-v3 --noises noisy
    .venv/bin/python experiments/campaign.py --launcher=submitit --slurm_partition cpu   # one Slurm job per run

Runs every (noise, task, method, seed) cell of experiments/main_comparison.py at this budget, with an
evaluation every EVAL_FREQ env steps (so each run is a learning curve), and keeps every finished run's small
JSON record under --records (default results/campaign/<noise>/, committed): a run whose record exists is not
run again, so the campaign continues on a fresh clone, on another machine, where the last launch stopped.
Each final policy is also evaluated in every execution mode it has (experiments/common/modes.py;
--no_eval_modes skips it). Then per (task, noise): IQM final success with 95% stratified bootstrap CIs, the IQM
differences CQN-AS - ACT, CQN-AS - CQN and CQN-AS - its K=1 ablation with CIs and the probability of
improvement (rliable), at the default and at each method's best execution mode, learning curves with 95%
bands, performance profiles, and wall-clock per run; written to <records>/summary.md and plots.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from experiments import common, main_comparison
from experiments.common import cluster

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 5
# Not drawer-open-v3: every method is at the ceiling there (results/README.md).
TASKS = ["push-v3", "pick-place-v3"]
NOISES = ["noisy", "very_noisy"]
METHODS = ["cqnas_k4", "cqnas_k16", "cqn", "cqnas_k1", "act", "cqnas_k4_act_prior", "cqnas_k4_act_prior_pref"]
OFFLINE_STEPS = 300
ONLINE_STEPS = 10_000
EVAL_FREQ = 1000  # env steps between evaluations
EVAL_EPISODES = 20
CQNAS = ["cqnas_k4", "cqnas_k16"]  # compared against the two baselines and the ablation below
REFERENCES = ["act", "cqn", "cqnas_k1"]  # K=1: the same critic without the action sequence
PRIOR = "cqnas_k4_act_prior"  # CQN-AS K=4 choosing between its sequence and the cell's ACT's (IBRL-style)
COMPARISONS = [(a, b) for a in CQNAS for b in REFERENCES] + [
    (PRIOR, "act"), (PRIOR, "cqnas_k4"), (PRIOR, "cqn"), (PRIOR, "cqnas_k4_act_prior_acting"),
    (f"{PRIOR}_pref", "act"), (f"{PRIOR}_pref", "cqnas_k4"), (f"{PRIOR}_pref", "cqn"), (f"{PRIOR}_pref", PRIOR),
    (f"{PRIOR}_pref", f"{PRIOR}_pref_acting"),
]  # fmt: skip


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default=str(SEEDS))
    p.add_argument("--tasks", nargs="+", default=TASKS)
    p.add_argument("--noises", nargs="+", default=NOISES)
    p.add_argument("--methods", nargs="+", default=METHODS)
    p.add_argument("--offline_steps", type=int, default=OFFLINE_STEPS)
    p.add_argument("--online_steps", type=int, default=ONLINE_STEPS)
    p.add_argument("--eval_freq", type=int, default=EVAL_FREQ)
    p.add_argument("--eval_episodes", type=int, default=EVAL_EPISODES)
    p.add_argument("--out", type=Path, default=common.ROOT / "outputs/experiments/campaign")
    p.add_argument("--records", type=Path, default=common.ROOT / "results/campaign")
    p.add_argument("--report_only", action="store_true", help="summarise the records, run nothing")
    p.add_argument("--no_eval_modes", dest="eval_modes", action="store_false",
                   help="skip evaluating each final policy in every execution mode (by default into its record, "
                   "so that summary.md compares each method at its best mode too)")  # fmt: skip
    cluster.add_args(p)  # --launcher=submitit: one Slurm (or local) job per run
    p.add_argument("--pass", dest="passthrough", nargs=argparse.REMAINDER, default=[],
                   help="the rest goes to main_comparison.py (e.g. --set ..., --act_set ..., --inprocess)")  # fmt: skip
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    args = parse(argv)
    plans = []
    for noise in args.noises:
        if args.report_only:
            continue
        cell_argv = [
            "--seeds", args.seeds, "--tasks", *args.tasks, "--pixel_tasks", "none", "--noise", noise,
            "--methods", *args.methods, "--offline_steps", str(args.offline_steps),
            "--online_steps", str(args.online_steps), "--eval_freq", str(args.eval_freq),
            "--eval_episodes", str(args.eval_episodes), "--out", str(args.out / noise),
            "--records", str(args.records / noise), *(["--eval_modes"] if args.eval_modes else []),
            *args.passthrough,
        ]  # fmt: skip
        if args.launcher == "local":
            main_comparison.main(cell_argv)
        else:
            plans.append(main_comparison.plan(cell_argv))
    if plans:  # waits for the jobs: the report below reads their records
        cluster.launch(args, plans)
    # the summary covers every committed record, not only this launch's noises (a one-cell launch must not
    # drop the other noise's tables from summary.md): the campaign's noises, then any other level on disk (this
    # launch's among them, its records now written)
    on_disk = sorted(p.parent.name for p in args.records.glob("*/runs"))
    records = {
        noise: [r for _, r in common.run_records(args.records / noise)]
        for noise in dict.fromkeys([*NOISES, *on_disk])
        if noise in on_disk
    }
    return report(records, args.records)


# ----------------------------------------------------------------------------------------------- report
def _label(records: list[dict], method: str) -> str:
    """What a method is called in tables and plots (its runs' label, e.g. "CQN-AS K=4")."""
    return next((r["label"] for r in records if r["method"] == method and r.get("label")), method)


def _scores(records: list[dict], method: str, task: str) -> np.ndarray:
    return np.array([r["final_success"] for r in records if r["method"] == method and r["task"] == task])


def comparisons(records: list[dict], task: str) -> list[dict]:
    """CQN-AS - reference: IQM difference [95% CI] and probability of improvement [95% CI], one task."""
    from cqnas_lerobot.stats import iqm_difference_ci, probability_of_improvement_ci

    rows = []
    for a, b in COMPARISONS:
        sa, sb = _scores(records, a, task), _scores(records, b, task)
        if len(sa) and len(sb):
            rows.append({"task": task, "a": a, "b": b, "n": (len(sa), len(sb)),
                         "iqm_diff": iqm_difference_ci(sa, sb), "p_improve": probability_of_improvement_ci(sa, sb)})  # fmt: skip
    return rows


def curves(records: list[dict], task: str) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{method: (env steps, IQM success, 95% CI [2, steps])} over the seeds that reached each step."""
    from cqnas_lerobot.stats import stratified_bootstrap_ci

    out = {}
    for method in dict.fromkeys(r["method"] for r in records if r["task"] == task):
        runs = [r for r in records if r["method"] == method and r["task"] == task]
        by_step: dict[int, list[float]] = {}
        for r in runs:
            for step, success in _curve_points(r):
                by_step.setdefault(step, []).append(success)
        steps = np.array(sorted(by_step))
        if len(steps) == 0:
            continue
        est = np.array([stratified_bootstrap_ci(np.array(by_step[s]), n_boot=500) for s in steps])
        out[method] = (steps, est[:, 0], est[:, 1:].T)
    return out


def _curve_points(record: dict) -> list[tuple[int, float]]:
    """(online env step, success) of a run: the offline phase's last evaluation at step 0, then the online
    ones; an offline-only method (ACT: no curve) is its one evaluation at step 0."""
    from cqnas_lerobot.analysis.campaign_records import offline_end_then_online

    curve = record.get("curve") or [
        {"phase": "offline", "update": 0, "success_rate": record["final_success"]}
    ]
    return [
        (0 if e["phase"] == "offline" else e["env_step"], e["success_rate"])
        for e in offline_end_then_online(curve)
    ]


def best_modes(records: list[dict], task: str) -> dict[str, tuple[str, list[str]]]:
    """{method: (its best mode, its modes)} over the runs with per-mode evaluations: the mode with the highest
    mean success over the seeds (chosen per method and cell, not per seed, so it is not tuned per run)."""
    from experiments.common.modes import modes_of

    out = {}
    for method in dict.fromkeys(r["method"] for r in records if r["task"] == task and modes_of(r)):
        runs = [modes_of(r) for r in records if r["method"] == method and r["task"] == task and modes_of(r)]
        modes = list(runs[0])
        means = {m: np.mean([r[m]["success"] for r in runs if m in r]) for m in modes}
        out[method] = (max(modes, key=lambda m: means[m]), modes)
    return out


def _mode_scores(records: list[dict], method: str, task: str, mode: str) -> np.ndarray:
    from experiments.common.modes import modes_of

    runs = [modes_of(r) for r in records if r["method"] == method and r["task"] == task and modes_of(r)]
    return np.array([r[mode]["success"] for r in runs])


def modes_tables(records: list[dict], task: str) -> list[str]:
    """Markdown: each method's final policy in each of its execution modes (mean over seeds), and the headline
    comparisons in the default modes and with each method at its best mode (the runs with modes only)."""
    from cqnas_lerobot.stats import iqm_difference_ci
    from experiments.common.modes import default_mode_of

    best = best_modes(records, task)
    if not best:
        return []
    lines = [
        "| method | runs | success per execution mode (mean over seeds) | best mode |",
        "| --- | --- | --- | --- |",
    ]
    for method, (mode, modes) in best.items():
        per = ", ".join(f"{m} {_mode_scores(records, method, task, m).mean():.2f}" for m in modes)
        lines.append(
            f"| {_label(records, method)} | {len(_mode_scores(records, method, task, mode))} | {per} | {mode} |"
        )
    if any(len(modes) == 1 for _, modes in best.values()):
        lines += ["", "K=1 methods (CQN, CQN-AS K=1) run the same actions in every mode: their final evaluation "
                  "is their one mode, first_action."]  # fmt: skip
    pairs = [(a, b) for a, b in COMPARISONS if a in best and b in best]
    if not pairs:
        return lines
    lines += ["", "| method | vs | runs | IQM difference, default modes [95% CI] | each at its best mode [95% CI] |",
              "| --- | --- | --- | --- | --- |"]  # fmt: skip
    defaults = {r["method"]: default_mode_of(r) for r in records if r["task"] == task}
    for a, b in pairs:
        d0 = iqm_difference_ci(*(_mode_scores(records, m, task, defaults[m]) for m in (a, b)))
        d1 = iqm_difference_ci(*(_mode_scores(records, m, task, best[m][0]) for m in (a, b)))
        n = (len(_mode_scores(records, a, task, best[a][0])), len(_mode_scores(records, b, task, best[b][0])))
        lines.append(f"| {_label(records, a)} | {_label(records, b)} | {n[0]} + {n[1]} | {d0[0]:+.2f} [{d0[1]:+.2f}, "
                     f"{d0[2]:+.2f}] | {d1[0]:+.2f} [{d1[1]:+.2f}, {d1[2]:+.2f}] ({best[a][0]} vs {best[b][0]}) |")  # fmt: skip
    return lines


def bc_prior_table(records: list[dict]) -> list[str]:
    """Markdown, per BC-prior run: its ACT alone, the hybrid after the offline phase (it can always take ACT's
    sequence) and at the end, and how often BC's sequence was taken (acting, TD target, final evaluation)."""
    runs = sorted(
        (r for r in records if r.get("act_success") is not None), key=lambda r: (r["method"], r["seed"])
    )
    if not runs:
        return []
    lines = ["| BC-prior run | seed | its ACT alone | hybrid after offline | hybrid final | BC taken: acting (online "
             "mean) | TD target (mean) | final evaluation | wall-clock: critic + ACT training (s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in runs:
        share = r.get("bc_share") or []
        acting = [x["acting"] for x in share if x.get("acting") is not None]
        target = [x["target"] for x in share if x.get("target") is not None]
        final = next(
            (e.get("bc_share") for e in reversed(r.get("curve") or []) if e.get("bc_share") is not None), None
        )
        mean = lambda xs: f"{np.mean(xs):.2f}" if xs else "-"  # noqa: E731
        lines.append(f"| {r['label']} | {r['seed']} | {r['act_success']:.2f} | {r['offline_success']:.2f} | "
                     f"{r['final_success']:.2f} | {mean(acting)} | {mean(target)} | "
                     f"{'-' if final is None else f'{final:.2f}'} | {r['critic_wall_s']:.0f} + {r['act_train_wall_s']:.0f} |")  # fmt: skip
    return lines


def start_state_table(records: list[dict]) -> list[str]:
    """Markdown: per held-out evaluation episode (the same start states for every run), how many of each
    method's seeds solve it at the end: whether methods fail on the same start states or on different ones."""
    by_method: dict[str, list[list[bool]]] = {}
    for r in records:
        by_method.setdefault(_label(records, r["method"]), []).append(r.get("final_successes") or [])
    n = min((len(s) for runs in by_method.values() for s in runs), default=0)
    if n == 0:
        return []
    lines = ["| seeds solving each evaluation episode (its start state) | " + " | ".join(map(str, range(n))) + " |",
             "| --- |" + " --- |" * n]  # fmt: skip
    for label, runs in by_method.items():
        solved = np.sum([s[:n] for s in runs], axis=0)
        lines.append(f"| {label} ({len(runs)} seeds) | " + " | ".join(str(int(k)) for k in solved) + " |")
    return lines


def report(records_by_noise: dict[str, list[dict]], records_dir: Path) -> dict:
    lines, result = ["# Campaign: CQN-AS vs ACT (BC) vs CQN on noisy demonstrations", ""], {}
    for noise, records in records_by_noise.items():
        for task in dict.fromkeys(r["task"] for r in records):
            mine = [r for r in records if r["task"] == task]
            rows = common.summarize(mine)
            comps = comparisons(mine, task)
            result[f"{noise}/{task}"] = {"summary": rows, "comparisons": comps}
            lines += [f"## {task}, {noise} demos", "", common.markdown_table(rows), ""]
            if comps:  # none where the records hold no reference method (e.g. one method at a longer budget)
                lines += ["| method | vs | runs | IQM difference [95% CI] | P(improvement) [95% CI] |",
                          "| --- | --- | --- | --- | --- |"]  # fmt: skip
            for c in comps:
                d, p = c["iqm_diff"], c["p_improve"]
                lines.append(f"| {_label(mine, c['a'])} | {_label(mine, c['b'])} | {c['n'][0]} + {c['n'][1]} | {d[0]:+.2f} [{d[1]:+.2f}, "
                             f"{d[2]:+.2f}] | {p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}] |")  # fmt: skip
            lines += ["", *bc_prior_table(mine), "", *modes_tables(mine, task), "", *start_state_table(mine)]
            labelled = {_label(mine, m): c for m, c in curves(mine, task).items()}
            plot_curves(labelled, records_dir / f"curves_{noise}_{task}.png", f"{task}, {noise}")
            lines += ["", f"![curves](curves_{noise}_{task}.png)", ""]
        plot_profiles(records, records_dir / f"profiles_{noise}.png", noise)
        lines += [f"![profiles](profiles_{noise}.png)", ""]
    common.write_text(records_dir / "summary.md", "\n".join(lines) + "\n")
    common.write_json(records_dir / "summary.json", result)
    print("\n".join(lines))
    return result


def plot_curves(by_method: dict, path: Path, title: str) -> None:
    with common.figure(path) as (_, [ax]):
        for method, (steps, iqm, ci) in by_method.items():
            if len(steps) == 1:  # offline-only (ACT): one evaluation, drawn as a level
                ax.axhline(iqm[0], ls="--", lw=1, color="0.3", label=f"{method} (offline only)")
                ax.axhspan(ci[0, 0], ci[1, 0], color="0.3", alpha=0.1)
                continue
            ax.plot(steps, iqm, marker="o", ms=3, label=method)
            ax.fill_between(steps, ci[0], ci[1], alpha=0.2)
        ax.set_xlabel("online env steps")
        ax.set_ylabel("IQM success (95% CI)")
        ax.set_ylim(0, 1.05)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)


def plot_profiles(records: list[dict], path: Path, noise: str) -> None:
    """Performance profiles over tasks x seeds (rliable): fraction of runs with final success > tau."""
    from cqnas_lerobot.stats import performance_profiles

    tasks = [t for t in TASKS if any(r["task"] == t for r in records)]  # the claim's cells only
    scores = {}
    for method in dict.fromkeys(r["method"] for r in records):
        per_task = [_scores(records, method, t) for t in tasks]
        n = min(len(s) for s in per_task)
        if n:
            scores[_label(records, method)] = np.stack([s[:n] for s in per_task])
    if not scores:
        return
    taus = np.linspace(0, 1, 21)
    profiles, bands = performance_profiles(scores, taus, n_boot=500)
    with common.figure(path) as (_, [ax]):
        for method, prof in profiles.items():
            ax.plot(taus, prof, label=method)
            ax.fill_between(taus, bands[method][0], bands[method][1], alpha=0.2)
        ax.set_xlabel("final success rate tau")
        ax.set_ylabel("fraction of runs > tau")
        ax.set_title(f"performance profiles, {noise} demos, tasks {tasks}", fontsize=9)
        ax.legend(fontsize=7)


if __name__ == "__main__":
    main()
