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
    return report(load_records(args.records), args.records)


def load_records(records_dir: Path) -> dict[str, list[dict]]:
    """{noise: its records} of every noise level with runs/ under records_dir, the campaign's first."""
    on_disk = sorted(p.parent.name for p in Path(records_dir).glob("*/runs"))
    return {
        noise: [r for _, r in common.run_records(Path(records_dir) / noise)]
        for noise in dict.fromkeys([*NOISES, *on_disk])
        if noise in on_disk
    }


# ----------------------------------------------------------------------------------------------- report
def _label(records: list[dict], method: str) -> str:
    """What a method is called in tables and plots (its runs' label, e.g. "CQN-AS K=4")."""
    return next((r["label"] for r in records if r["method"] == method and r.get("label")), method)


def _scores(records: list[dict], method: str, task: str) -> np.ndarray:
    return np.array([r["final_success"] for r in records if r["method"] == method and r["task"] == task])


def _seeds(records: list[dict], method: str, task: str) -> list[int]:
    return sorted(r["seed"] for r in records if r["method"] == method and r["task"] == task)


def comparisons(records: list[dict], task: str) -> list[dict]:
    """CQN-AS - reference: IQM difference [95% CI] and probability of improvement [95% CI], one task, where
    both hold the same seeds; other pairs are listed with their seed counts and no interval (`iqm_diff` None)."""
    from experiments.common.stats import improvement_interval, iqm_difference_interval

    rows = []
    for a, b in COMPARISONS:
        sa, sb = _scores(records, a, task), _scores(records, b, task)
        if len(sa) and len(sb):
            same = _seeds(records, a, task) == _seeds(records, b, task)
            rows.append({"task": task, "a": a, "b": b, "n": (len(sa), len(sb)), "same_seeds": same,
                         "iqm_diff": iqm_difference_interval(sa, sb) if same else None,
                         "p_improve": improvement_interval(sa, sb) if same else None})  # fmt: skip
    return rows


def _unequal(records: list[dict], a: str, b: str, task: str) -> str:
    sa, sb = _seeds(records, a, task), _seeds(records, b, task)
    return f"not compared: seeds {_seed_list(sa)} vs {_seed_list(sb)}"


def _seed_list(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def curves(records: list[dict], task: str) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{method: (env steps, IQM success, 95% CI [2, steps])} over the seeds that reached each step."""
    from experiments.common.stats import iqm_interval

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
        est = np.array([iqm_interval(np.array(by_step[s])) for s in steps])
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


def _mode_runs(records: list[dict], method: str, task: str) -> list[dict]:
    """The runs of a method with per-mode results (the record itself, modes_of(r) being its modes)."""
    from experiments.common.modes import modes_of

    return [r for r in records if r["method"] == method and r["task"] == task and modes_of(r)]


def best_modes(records: list[dict], task: str) -> dict[str, tuple[str, list[str]]]:
    """{method: (its best mode, its modes)} over the runs with per-mode evaluations: the mode with the highest
    IQM over the seeds (the statistic the tables report), chosen per method and cell, not per seed. Where every
    run also has its modes on the validation start states (`modes_validation`: other seeds, as many episodes)
    the choice is made there only (chosen_on: "validation"); otherwise it is made on the very episodes it is
    then reported on ("in-sample"). Ties on the IQM go to the higher mean, then to the earlier mode (the default
    first)."""
    from cqnas_lerobot.stats import iqm
    from experiments.common.modes import modes_of

    out = {}
    for method in dict.fromkeys(r["method"] for r in records if r["task"] == task and modes_of(r)):
        runs = _mode_runs(records, method, task)
        modes = list(modes_of(runs[0]))
        chosen_on = _chosen_on(runs)
        source = (
            [r["modes_validation"] for r in runs]
            if chosen_on == "validation"
            else [modes_of(r) for r in runs]
        )
        values = {m: np.array([r[m]["success"] for r in source if m in r]) for m in modes}
        score = {m: (iqm(v), float(np.mean(v))) for m, v in values.items()}  # ties on the IQM: the mean
        out[method] = (max(modes, key=lambda m: score[m]), modes)
    return out


def _chosen_on(runs: list[dict]) -> str:
    """How a method's best mode is chosen over these runs: "validation", "in-sample", or "one mode" (K=1)."""
    from experiments.common.modes import modes_of

    modes = list(modes_of(runs[0]))
    if len(modes) == 1:
        return "one mode"
    if all(set(modes) <= set(r.get("modes_validation") or {}) for r in runs):
        return "validation"
    return "in-sample"


def chosen_on(records: list[dict], task: str) -> dict[str, str]:
    """{method: how best_modes chose its mode}."""
    from experiments.common.modes import modes_of

    methods = dict.fromkeys(r["method"] for r in records if r["task"] == task and modes_of(r))
    return {m: _chosen_on(_mode_runs(records, m, task)) for m in methods}


def _mode_scores(records: list[dict], method: str, task: str, mode: str) -> np.ndarray:
    from experiments.common.modes import modes_of

    return np.array([modes_of(r)[mode]["success"] for r in _mode_runs(records, method, task)])


def modes_tables(records: list[dict], task: str) -> list[str]:
    """Markdown: each method's final policy in each of its execution modes (IQM over seeds), and the headline
    comparisons in the default modes and with each method at its best mode (the runs with modes only; pairs
    with the same seeds only)."""
    from cqnas_lerobot.stats import iqm
    from experiments.common.modes import default_mode_of
    from experiments.common.stats import iqm_difference_interval

    best = best_modes(records, task)
    if not best:
        return []
    how = chosen_on(records, task)
    lines = [
        "| method | runs | success per execution mode (IQM over seeds) | best mode | chosen on |",
        "| --- | --- | --- | --- | --- |",
    ]
    for method, (mode, modes) in best.items():
        per = ", ".join(f"{m} {iqm(_mode_scores(records, method, task, m)):.2f}" for m in modes)
        on = {"validation": "validation start states (seeds 150000+)", "one mode": "-",
              "in-sample": "**in-sample** (these start states: no validation results)"}[how[method]]  # fmt: skip
        lines.append(f"| {_label(records, method)} | {len(_mode_scores(records, method, task, mode))} | {per} | "
                     f"{mode} | {on} |")  # fmt: skip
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
        n = (len(_mode_runs(records, a, task)), len(_mode_runs(records, b, task)))
        chosen = f"({best[a][0]} vs {best[b][0]}{_in_sample_mark(how, a, b)})"
        seeds = [sorted(r["seed"] for r in _mode_runs(records, m, task)) for m in (a, b)]
        if seeds[0] != seeds[1]:
            text = f"not compared: seeds {_seed_list(seeds[0])} vs {_seed_list(seeds[1])}"
            lines.append(
                f"| {_label(records, a)} | {_label(records, b)} | {n[0]} + {n[1]} | {text} | {chosen} |"
            )
            continue
        d0 = iqm_difference_interval(*(_mode_scores(records, m, task, defaults[m]) for m in (a, b)))
        d1 = iqm_difference_interval(*(_mode_scores(records, m, task, best[m][0]) for m in (a, b)))
        lines.append(
            f"| {_label(records, a)} | {_label(records, b)} | {n[0]} + {n[1]} | {_ci(d0)} | {_ci(d1)} {chosen} |"
        )
    return lines


def _in_sample_mark(how: dict, a: str, b: str) -> str:
    marks = [m for m in (a, b) if how.get(m) == "in-sample"]
    return "; chosen in-sample" if marks else ""


def _ci(d) -> str:
    return f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}]"


def bc_share_means(record: dict) -> tuple[float | None, float | None]:
    """How often BC's sequence was taken over the online phase (env step > 0): acting, TD target; None where
    the record logs none (the acting-only ablation has no TD-target share)."""
    online = [x for x in record.get("bc_share") or [] if x.get("env_step", 0) > 0]
    mean = lambda key: (  # noqa: E731
        float(np.mean([x[key] for x in online if x.get(key) is not None]))
        if any(x.get(key) is not None for x in online)
        else None
    )
    return mean("acting"), mean("target")


def bc_prior_table(records: list[dict]) -> list[str]:
    """Markdown, per BC-prior run: its ACT alone, the hybrid after the offline phase (it can always take ACT's
    sequence) and at the end, and how often BC's sequence was taken (online phase: acting, TD target; the final
    evaluation); then each hybrid method against the ACTs it started from, paired by seed."""
    runs = sorted(
        (r for r in records if r.get("act_success") is not None), key=lambda r: (r["method"], r["seed"])
    )
    if not runs:
        return []
    lines = ["| BC-prior run | seed | its ACT alone | hybrid after offline | hybrid final | BC taken: acting (online "
             "mean) | TD target (online mean) | final evaluation | wall-clock: critic + ACT training (s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in runs:
        acting, target = bc_share_means(r)
        final = next(
            (e.get("bc_share") for e in reversed(r.get("curve") or []) if e.get("bc_share") is not None), None
        )
        lines.append(f"| {r['label']} | {r['seed']} | {r['act_success']:.2f} | {r['offline_success']:.2f} | "
                     f"{r['final_success']:.2f} | {fmt(acting)} | {fmt(target)} | {fmt(final)} | "
                     f"{r['critic_wall_s']:.0f} + {r['act_train_wall_s']:.0f} |")  # fmt: skip
    lines += ["", "| BC-prior method | runs | hybrid - the ACT it started from (its record's act_success), IQM "
              "difference [95% CI, paired by seed] | higher / lower / equal |", "| --- | --- | --- | --- |"]  # fmt: skip
    for method in dict.fromkeys(r["method"] for r in runs):
        mine = [r for r in runs if r["method"] == method]
        d, hybrid, act = own_act_difference(mine)
        lines.append(f"| {mine[0]['label']} | {len(mine)} | {_ci(d)} | {(hybrid > act).sum()} / "
                     f"{(hybrid < act).sum()} / {(hybrid == act).sum()} |")  # fmt: skip
    return lines


def own_act_difference(runs: list[dict]):
    """(IQM difference hybrid - its own ACT [95% CI], paired by seed; hybrid scores; ACT scores)."""
    from experiments.common.stats import paired_difference_interval

    hybrid = np.array([r["final_success"] for r in runs])
    act = np.array([r["act_success"] for r in runs])
    return paired_difference_interval(hybrid, act), hybrid, act


def fmt(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def earlier_runs_table(records: list[dict]) -> list[str]:
    """Markdown: the records that hold an earlier result of the same run (`earlier_run`: trained again, on
    another CPU or for its execution modes); every table above uses the current result."""
    twice = sorted((r for r in records if r.get("earlier_run")), key=lambda r: (r["method"], r["seed"]))
    if not twice:
        return []
    lines = ["Records trained twice (the same seed and config; the earlier result kept under `earlier_run`): "
             "every table above uses the current one.", "",
             "| method | seed | current final success | earlier final success | current - earlier | episodes that differ |",
             "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in twice:
        e, now = r["earlier_run"], r["final_success"]
        differ = _episodes_differ(r.get("final_successes"), e.get("final_successes"))
        lines.append(f"| {r['label']} | {r['seed']} | {now:.2f} | {e['final_success']:.2f} | "
                     f"{now - e['final_success']:+.2f} | {differ} |")  # fmt: skip
    return lines


def _episodes_differ(a, b) -> str:
    if not a or not b or len(a) != len(b):
        return "-"
    return str(sum(x != y for x, y in zip(a, b)))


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


STATISTICS = (
    "Generated by `experiments/campaign.py` from the records beside it. IQM over seeds; 95% percentile intervals "
    "of the bootstrap over seeds, exact (every one of the n^n resamples) for up to 5 seeds, else 10,000 draws; "
    "two methods are compared only where they hold the same seeds (other pairs: their seeds, no interval)."
)


def report(records_by_noise: dict[str, list[dict]], records_dir: Path) -> dict:
    lines, result = ["# Campaign: CQN-AS vs ACT (BC) vs CQN on noisy demonstrations", "", STATISTICS, ""], {}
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
                d, p, n = c["iqm_diff"], c["p_improve"], f"{c['n'][0]} + {c['n'][1]}"
                if d is None:  # other seeds on each side: no interval
                    lines.append(f"| {_label(mine, c['a'])} | {_label(mine, c['b'])} | {n} | "
                                 f"{_unequal(mine, c['a'], c['b'], task)} | - |")  # fmt: skip
                    continue
                lines.append(f"| {_label(mine, c['a'])} | {_label(mine, c['b'])} | {n} | {_ci(d)} | "
                             f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}] |")  # fmt: skip
            lines += ["", *bc_prior_table(mine), "", *modes_tables(mine, task), "", *start_state_table(mine)]
            lines += ["", *earlier_runs_table(mine)]
            labelled = {_label(mine, m): c for m, c in curves(mine, task).items()}
            plot_curves(labelled, records_dir / f"curves_{noise}_{task}.png", f"{task}, {noise}")
            lines += ["", f"![curves](curves_{noise}_{task}.png)", ""]
        plot_profiles(records, records_dir / f"profiles_{noise}.png", noise)
        lines += [f"![profiles](profiles_{noise}.png)", ""]
    common.write_text(records_dir / "summary.md", "\n".join(lines) + "\n")
    common.write_record(records_dir / "summary.json", result)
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

    present = list(dict.fromkeys(r["task"] for r in records))
    tasks = [t for t in TASKS if t in present] or present  # the claim's cells; else the tasks run (--tasks)
    scores = {}
    for method in dict.fromkeys(r["method"] for r in records):
        per_task = [_scores(records, method, t) for t in tasks]
        n = min((len(s) for s in per_task), default=0)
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
