"""CQN-AS with ACT as a BC prior: results/campaign/bc_prior.md, generated from the committed run records
(nothing is trained here; every number in it is computed below).

    .venv/bin/python experiments/bc_prior_report.py      # writes results/campaign/bc_prior.md

The runs are experiments/campaign.py's `cqnas_k4_act_prior*` methods (the campaign's recipe and budget). Each
hybrid is compared with the ACT it started from (`act_success` in its own record; its per-episode outcomes
`act_successes` where the record has them), paired by seed, and with the cell's ACT record (the campaign's ACT
of the same seeds, which may be another training of the same seed). Intervals: experiments/common/stats.py
(exact bootstrap for up to 5 seeds). What the records do not hold (the diagnosis of IBRL's argmax on one
checkpoint, the speed benchmark) is in results/campaign/bc_prior_notes.md, written by hand.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cqnas_lerobot.analysis.campaign_records import read_records
from experiments import campaign
from experiments.common.modes import default_mode_of, modes_of
from experiments.common.report import write_up_main
from experiments.common.stats import (
    improvement_interval,
    iqm_difference_interval,
    iqm_interval,
    paired_difference_interval,
)

METHODS = {  # method -> short name in the tables
    "cqnas_k4_act_prior": "IBRL's argmax",
    "cqnas_k4_act_prior_pref": "preference 0.01 (the demo margin)",
    "cqnas_k4_act_prior_pref_acting": "preference 0.01, acting only (no bootstrap proposal)",
    "cqnas_k4_act_prior_pref_noise_executed": "preference 0.01, noise on the executed action",
}
# the pilot's choice (the highest hybrid - its ACT at no extra cost), run at five seeds under campaign/proposals/
CHOSEN = "cqnas_k4_act_prior_pref_noise_executed"
CELLS = [
    ("noisy", "push-v3"),
    ("noisy", "pick-place-v3"),
    ("very_noisy", "push-v3"),
    ("very_noisy", "pick-place-v3"),
]
SEEDS = campaign.SEEDS


def load(results: Path) -> dict[tuple[str, str], list[dict]]:
    """{(noise, task): every record of the cell} (the hybrids' and the references')."""
    out = {}
    for noise, task in CELLS:
        records = [r for _, r in read_records(results / noise, f"runs/state/*/{task}/seed*.json")]
        if any(r["method"] in METHODS for r in records):
            out[noise, task] = records
    return out


def _f(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def _ci(d) -> str:
    return f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}]"


def _iqm(x) -> str:
    d = iqm_interval(np.asarray(x, float))
    return f"{d[0]:.2f} [{d[1]:.2f}, {d[2]:.2f}]"


def _range(xs, digits=2) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    lo, hi = min(xs), max(xs)
    return (
        f"{lo:.{digits}f}" if round(lo, digits) == round(hi, digits) else f"{lo:.{digits}f}-{hi:.{digits}f}"
    )


def _runs(records, method):
    return sorted((r for r in records if r["method"] == method), key=lambda r: r["seed"])


def _seeds(runs) -> str:
    """'seeds 0-4', 'seed 0'."""
    seeds = [r["seed"] for r in runs]
    return ("seed " if len(seeds) == 1 else "seeds ") + campaign._seed_list(seeds)


def _curve_at(record, step):
    return next(
        (e for e in record.get("curve") or [] if e.get("env_step") == step and e["phase"] == "online"), None
    )


def _lowest_mean_evaluation(runs) -> tuple[float, int]:
    """The lowest online evaluation's success, mean over the runs, and the env step it is at."""
    steps = sorted({e["env_step"] for r in runs for e in r["curve"] if e["phase"] == "online"})
    means = [np.mean([(_curve_at(r, t) or {}).get("success_rate", np.nan) for r in runs]) for t in steps]
    low = int(np.nanargmin(means))
    return float(means[low]), steps[low]


def _offline_end(record):
    return next((e for e in reversed(record.get("curve") or []) if e["phase"] == "offline"), None)


def _levels(r) -> list[str]:
    """After the offline phase, at 1k, the lowest online evaluation, the end."""
    online = [e["success_rate"] for e in r.get("curve") or [] if e["phase"] == "online"]
    at1k = _curve_at(r, 1000)
    return [
        f"{r['offline_success']:.2f}",
        _f(at1k and at1k["success_rate"]),
        _f(min(online, default=None)),
        f"{r['final_success']:.2f}",
    ]


def status(cells) -> list[str]:
    parts = []
    for (noise, task), records in cells.items():
        have = [f"{METHODS[m]} {_seeds(_runs(records, m))}" for m in METHODS if _runs(records, m)]
        parts.append(f"{task} {noise}: " + "; ".join(have))
    return ["**Records:** " + ". ".join(parts) + ".", ""]


def run_table(records) -> list[str]:
    lines = ["| run | seed | its ACT alone | hybrid after the offline phase | hybrid at the end | BC's sequence taken, online "
             "mean: acting / TD target | online episodes solved |", "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for method in METHODS:
        for r in _runs(records, method):
            acting, target = campaign.bc_share_means(r)
            solved = f"{r.get('online_successes')} of {r.get('online_episodes')}"
            lines.append(f"| {METHODS[method]} | {r['seed']} | {r['act_success']:.2f} | {r['offline_success']:.2f} | "
                         f"{r['final_success']:.2f} | {_f(acting)} / {_f(target)} | {solved} |")  # fmt: skip
    return lines + [""]


def _act_record(records, seed):
    return next((r for r in records if r["method"] == "act" and r["seed"] == seed), None)


def _start_states(runs, records) -> str:
    """Start states the hybrid solves that its ACT does not, and the reverse, seed by seed: against its own ACT's
    per-episode outcomes where the record has them, else not stated."""
    gained, lost, missing = [], [], 0
    for r in runs:
        act = r.get("act_successes")
        if not act or not r.get("final_successes"):
            missing += 1
            continue
        gained.append(sum(h and not a for h, a in zip(r["final_successes"], act)))
        lost.append(sum(a and not h for h, a in zip(r["final_successes"], act)))
    if not gained:
        return ("per start state: not recorded (no record here holds its ACT's per-episode "
                "outcomes, `act_successes`; records written since do)")  # fmt: skip
    text = f"per start state against its own ACT: adds {', '.join(map(str, gained))}, loses {', '.join(map(str, lost))}"
    return text + (f" ({missing} records without `act_successes`)" if missing else "")


def method_summary(records, method) -> list[str]:
    runs = _runs(records, method)
    hybrid = np.array([r["final_success"] for r in runs])
    own = np.array([r["act_success"] for r in runs])
    d, _, _ = campaign.own_act_difference(runs)
    diffs = ", ".join(f"{x:+.2f}" for x in hybrid - own)
    lines = [f"- **{METHODS[method]}**, {_seeds(runs)}: IQM {_iqm(hybrid)}; the ACTs it started from "
             f"{_iqm(own)}; hybrid - its own ACT {_ci(d)} (paired by seed; per seed {diffs}: higher in "
             f"{(hybrid > own).sum()}, lower in {(hybrid < own).sum()}); {_start_states(runs, records)}."]  # fmt: skip
    acts = [r for r in records if r["method"] == "act"]
    same = sorted(r["seed"] for r in acts) == [r["seed"] for r in runs]
    if acts and same:
        cell_act = np.array([r["final_success"] for r in sorted(acts, key=lambda r: r["seed"])])
        p = improvement_interval(hybrid, cell_act)
        lines.append(f"  Against the cell's ACT records (IQM {_iqm(cell_act)}, independent): "
                     f"{_ci(iqm_difference_interval(hybrid, cell_act))}, P(improvement) {p[0]:.2f}.")  # fmt: skip
    elif acts:
        lines.append(f"  Against the cell's ACT records: not compared ({_seeds(runs)} vs "
                     f"{_seeds(sorted(acts, key=lambda r: r['seed']))}).")  # fmt: skip
    lines += _best_modes_line(records, method, runs)
    return lines


def _best_modes_line(records, method, runs) -> list[str]:
    task = runs[0]["task"]
    best, how = campaign.best_modes(records, task), campaign.chosen_on(records, task)
    if method not in best or "act" not in best:
        return []
    mine, act = campaign._mode_runs(records, method, task), campaign._mode_runs(records, "act", task)
    if sorted(r["seed"] for r in mine) != sorted(r["seed"] for r in act):
        return [f"  Each at its best execution mode: not compared ({_seeds(mine)} with modes vs "
                f"{_seeds(sorted(act, key=lambda r: r['seed']))})."]  # fmt: skip
    d = iqm_difference_interval(
        *(campaign._mode_scores(records, m, task, best[m][0]) for m in (method, "act"))
    )
    chosen = (
        "chosen on the validation start states"
        if {how[method], how["act"]} == {"validation"}
        else (
            "**chosen in-sample**, on the very start states they are scored on (no validation results in these records)"
        )
    )
    return [f"  Each at its best execution mode (hybrid {best[method][0]}, ACT {best['act'][0]}; {chosen}), against "
            f"the cell's ACT records: {_ci(d)}."]  # fmt: skip


def acting_only(records) -> list[str]:
    a, b = _runs(records, "cqnas_k4_act_prior_pref"), _runs(records, "cqnas_k4_act_prior_pref_acting")
    if not a or not b:
        return []
    if [r["seed"] for r in a] != [r["seed"] for r in b]:
        return [
            f"Acting only against the bootstrap proposal: not compared ({_seeds(a)} vs {_seeds(b)}).",
            "",
        ]
    sa, sb = (np.array([r["final_success"] for r in x]) for x in (a, b))
    p = improvement_interval(sa, sb)
    per = lambda xs: " / ".join(f"{x:.2f}" for x in xs)  # noqa: E731
    shares = [e.get("bc_share") for r in b for e in [_offline_end(r)] if e]
    at1k = [e.get("bc_share") for r in b for e in [_curve_at(r, 1000)] if e]
    return [f"**Without the bootstrap proposal** (acting only; the TD target bootstraps from the critic's own greedy "
            f"sequence): {_seeds(b)} end at {per(sb)} against {per(sa)} with it; IQM {_iqm(sb)}; with - "
            f"without {_ci(iqm_difference_interval(sa, sb))}, P(improvement) {p[0]:.2f} ({len(sa)} + {len(sb)} "
            f"seeds). ACT's share of the evaluation's decisions: {_range(shares)} after the offline phase, "
            f"{_range(at1k)} at 1k env steps.", ""]  # fmt: skip


def early_online(records) -> list[str]:
    """BC's share of the evaluation's decisions and success, after the offline phase and at 1k env steps."""
    lines = []
    for method in METHODS:
        runs = _runs(records, method)
        ends = [(_offline_end(r), _curve_at(r, 1000)) for r in runs]
        ends = [(o, e) for o, e in ends if o and e]
        if not ends:
            continue
        lines.append(f"- {METHODS[method]}: ACT's share of the evaluation's decisions {_range([o.get('bc_share') for o, _ in ends])} "
                     f"after the offline phase, {_range([e.get('bc_share') for _, e in ends])} at 1k env steps; success "
                     + ", ".join(f"{o['success_rate']:.2f} -> {e['success_rate']:.2f}" for o, e in ends)
                     + f" ({_seeds(runs)}).")  # fmt: skip
    return (
        ["After the offline phase and at the first online evaluation (1k env steps):", "", *lines, ""]
        if lines
        else []
    )


def act_retrained(cells) -> list[str]:
    """The hybrids' ACTs against the cell's ACT records: the same seed, trained again where the hybrid ran."""
    rows = []
    for (noise, task), records in cells.items():
        for method in METHODS:
            for r in _runs(records, method):
                a = _act_record(records, r["seed"])
                if a is None:
                    continue
                earlier = (a.get("earlier_run") or {}).get("final_success")
                if r["act_success"] != a["final_success"]:
                    rows.append(f"| {task} {noise} | {METHODS[method]} | {r['seed']} | {r['act_success']:.2f} | "
                                f"{a['final_success']:.2f} | {_f(earlier)} |")  # fmt: skip
    head = ["Where a hybrid's ACT (trained again by the hybrid's launch, on its machine) ended elsewhere than the cell's "
            "ACT record of the same seed; every other hybrid's ACT has its cell's ACT record's success rate:", "",
            "| cell | run | seed | the hybrid's ACT | the cell's ACT record | that record's earlier_run |",
            "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    return (
        [*head, *rows, ""] if rows else ["Every hybrid's ACT has its cell's ACT record's success rate.", ""]
    )


def cost(cells) -> list[str]:
    runs = [r for records in cells.values() for r in records if r["method"] in METHODS]
    critic = [r.get("critic_wall_s") for r in runs]
    act = [r.get("act_train_wall_s") for r in runs]
    return ["## Cost", "", f"Wall-clock over the {len(runs)} BC-prior runs (two jobs at a time on 2-core CPUs): the critic "
            f"part {_range(critic, 0)} s, its ACT's training {_range(act, 0)} s. Per update and per acting step: "
            "[bc_prior_notes.md](bc_prior_notes.md) and [bench/README.md](../../bench/README.md).", ""]  # fmt: skip


PILOT = Path("proposals/noisy/runs/state")  # under results/campaign/: issue 41's pilot (pick-place-v3)
PILOT_SEEDS = (0, 1)
PILOT_TASK = "pick-place-v3"
PILOT_METHODS = {
    "cqnas_k4_act_prior_pref_perturb6": "+ 6 perturbed chunks (std 0.1)",
    "cqnas_k4_act_prior_pref_bconly2000": "ACT alone for the first 2000 env steps",
    "cqnas_k4_act_prior_pref_box0.2": "+ the critic's search within +-0.2 of the chunk",
    "cqnas_k4_act_prior_pref_calql": "+ Cal-QL's calibrated push-down (weight 1)",
    "cqnas_k4_act_prior_pref_noise_executed": "exploration noise on the executed action (ACT's chunk too)",
    "cqnas_k4_act_prior_pref_noise_executed_min2": "the noise on the executed action + the minimum of 2 critics",
    "cqnas_k4_act_prior_pref_noise_executed_bconly2000": "the noise on the executed action + ACT alone for 2000 steps",
    "cqnas_k4_act_prior_pref": "preference 0.01 alone (the control)",
}


def _pilot_records(results: Path) -> list[dict]:
    """Every record of the pilot's cell (every method and seed, issue 41's runs past the pilot's seeds too)."""
    return [r for _, r in read_records(results / "campaign" / PILOT, f"*/{PILOT_TASK}/seed*.json")]


def _critic_wall(record) -> str:
    """The critic part's wall-clock; a lower bound where a launch was killed before its time was counted."""
    wall, made = record.get("critic_wall_s") or 0, record.get("launches")
    counted = record.get("counted_launches")
    if made is not None and counted < made:
        return f">= {wall:.0f} s ({counted} of {made} launches counted)"
    return f"{wall:.0f} s"


def _paired_states(runs) -> tuple[float, float, float] | None:
    """Hybrid - its own ACT over every (seed, start state) pair: mean and a 95% bootstrap interval over the
    pairs (10k draws, fixed seed); None where a record lacks its ACT's per-episode outcomes."""
    if not all(r.get("act_successes") for r in runs):
        return None
    return _pair_interval([(r["final_successes"], r["act_successes"]) for r in runs])


def _pair_interval(outcomes) -> tuple[float, float, float]:
    """Mean of a - b over the start states of every (a, b) pair of per-episode outcome lists, and its 95%
    bootstrap interval over those states (10k draws, fixed seed)."""
    x = np.asarray(
        [float(h) - float(a) for ours, theirs in outcomes for h, a in zip(ours, theirs, strict=True)]
    )
    draws = np.random.default_rng(0).integers(0, len(x), (10_000, len(x)))
    lo, hi = np.percentile(x[draws].mean(1), [2.5, 97.5])
    return float(x.mean()), float(lo), float(hi)


def _at_validated_best_modes(records, method, runs) -> str | None:
    """Hybrid - its own ACT, each at its best execution mode chosen on the validation start states (over the
    pilot's seeds of each), paired by start state; None where the modes or ACT's validation are missing."""
    best = campaign.best_modes(records, PILOT_TASK)
    chosen = campaign.chosen_on(records, PILOT_TASK)
    if chosen.get(method) != "validation" or chosen.get("act") != "validation":
        return None
    acts = {r["seed"]: r for r in _runs(records, "act")}
    if not all(r["seed"] in acts for r in runs):
        return None
    (ours, _), (theirs, _) = best[method], best["act"]
    d = _pair_interval(
        [(r["modes"][ours]["successes"], acts[r["seed"]]["modes"][theirs]["successes"]) for r in runs]
    )
    return f"at the validated best modes ({ours} against ACT's {theirs}) {_ci(d)}"


def pilot(results: Path) -> list[str]:
    """Issue 41's pilot: several candidates per state, a BC-only warm-up, a calibrated critic and the noise's
    placement, against each seed's own ACT."""
    records = [r for r in _pilot_records(results) if r["seed"] in PILOT_SEEDS]
    if not any(r["method"] in PILOT_METHODS for r in records):
        return []
    lines = ["## Candidates for the online phase: the pilot (pick-place-v3, noisy)", "",
             "Several candidates per state, a BC-only warm-up, Cal-QL's calibrated critic and where the exploration "
             "noise goes, each on its own beside the control (Cal-QL's arm never bound, ran bit-identical to the "
             "control and was stopped: [bc_prior_notes.md](bc_prior_notes.md)); and on the chosen arm (the noise "
             "on the executed action) the choice by the minimum of two critics' scores "
             "(`--policy.choice_critics=2`, IBRL's ensemble minimum).", "",
             "The same recipe and budget as above, on the cell where the online phase added nothing; every hybrid "
             "of a seed starts from the same ACT (its folder and per-episode outcomes in the record), so "
             "'hybrid - ACT' is paired by start state. Records: "
             f"[{PILOT}](proposals/noisy/runs/state/); command: `experiments/main_comparison.py --seeds 0,1 "
             "--tasks pick-place-v3 --pixel_tasks none --noise noisy --methods <method> --offline_steps 300 "
             "--online_steps 10000 --eval_freq 1000 --eval_episodes 20 --records "
             "results/campaign/proposals/noisy --out outputs/experiments/proposals/noisy --eval_modes` with the `--set` flags "
             "above.", "",
             "| run | seed | its ACT | after the offline phase | at 1k | lowest online evaluation | at the end | "
             "online gain | hybrid - its ACT | BC's sequence taken, online mean: acting / target | critic wall-clock |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    summary = []
    for method, name in PILOT_METHODS.items():
        runs = _runs(records, method)
        for r in runs:
            acting_target = campaign.bc_share_means(r)
            lines.append(f"| {name} | {r['seed']} | {r['act_success']:.2f} | " + " | ".join(_levels(r)) + " | "
                         f"{r['final_success'] - r['offline_success']:+.2f} | "
                         f"{r['final_success'] - r['act_success']:+.2f} | {_f(acting_target[0])} / "
                         f"{_f(acting_target[1])} | {_critic_wall(r)} |")  # fmt: skip
        if not runs:
            continue
        offline = np.mean([r["offline_success"] for r in runs])
        lowest, lowest_step = _lowest_mean_evaluation(runs)
        paired = _paired_states(runs)
        at_best = _at_validated_best_modes(records, method, runs)
        summary.append(
            f"- **{name}** ({_seeds(runs)}): mean at the end {np.mean([r['final_success'] for r in runs]):.2f}; "
            f"online gain {np.mean([r['final_success'] - r['offline_success'] for r in runs]):+.2f} (goal >= "
            f"+0.10); lowest evaluation (mean over seeds) {lowest:.2f} at {lowest_step} env steps against "
            f"{offline:.2f} after the offline phase (goal: >= {offline - 0.05:.2f}); hybrid - its own ACT "
            f"{np.mean([r['final_success'] - r['act_success'] for r in runs]):+.2f}"
            + (f", per start state {_ci(paired)} over {len(runs) * len(runs[0]['final_successes'])} pairs"
               if paired else "") + " (goal >= +0.10)" + (f"; {at_best}" if at_best else "") + "."
        )  # fmt: skip
    return [*lines, "", *summary, "",
            "Two seeds: a pilot that ranks the candidates, not a claim; the intervals are over start states of "
            "two seeds and do not cover seed-to-seed variation.", ""]  # fmt: skip


def chosen_at_five_seeds(results: Path) -> list[str]:
    """The pilot's choice on each cell where it has more seeds than the pilot's, against its own ACTs."""
    lines = []
    for (noise, task), records in load(results / "campaign" / "proposals").items():
        records = [r for r in records if r["method"] in (CHOSEN, "act")]
        if len(_runs(records, CHOSEN)) <= len(PILOT_SEEDS):
            continue
        # the pilot's seeds chose this arm: the seeds past them are the estimate free of that selection
        held_out = [r for r in records if r["seed"] not in PILOT_SEEDS] if task == PILOT_TASK else []
        unseen = []
        if len(_runs(held_out, CHOSEN)) > 1:
            unseen = ["The same at the seeds the pilot did not see (its choice was made on seeds "
                      f"{campaign._seed_list(PILOT_SEEDS)}):", "", *goals(held_out, CHOSEN)]  # fmt: skip
        lines += [f"## The pilot's choice at more seeds: {task}, {noise} demos", "", *run_table(records),
                  *goals(records, CHOSEN), *unseen,
                  *early_online(records)]  # fmt: skip
    return lines


ON_THE_CHOSEN_ARM = (
    "cqnas_k4_act_prior_pref_noise_executed_min2",
    "cqnas_k4_act_prior_pref_noise_executed_bconly2000",
)


def beyond_the_pilot_seeds(results: Path) -> list[str]:
    """The candidates built on the chosen arm, at the seeds past the pilot's (where the chosen arm dipped),
    each seed beside the chosen arm's run of the same seed and ACT."""
    records = _pilot_records(results)
    chosen = {r["seed"]: r for r in _runs(records, CHOSEN)}
    rows, summary = [], []
    for method in ON_THE_CHOSEN_ARM:
        runs = [r for r in _runs(records, method) if r["seed"] not in PILOT_SEEDS and r["seed"] in chosen]
        for r in runs:
            rows.append(f"| {PILOT_METHODS[method]} | {r['seed']} | {r['act_success']:.2f} | "
                        + " / ".join(_levels(chosen[r["seed"]])) + " | " + " / ".join(_levels(r)) + " |")  # fmt: skip
        if runs:
            theirs = [chosen[r["seed"]] for r in runs]
            lowest, step = _lowest_mean_evaluation(runs)
            offline = np.mean([r["offline_success"] for r in runs])
            versus_chosen = [
                a["final_success"] - b["final_success"] for a, b in zip(runs, theirs, strict=True)
            ]
            summary.append(f"- **{PILOT_METHODS[method]}** ({_seeds(runs)}): end - the chosen arm's "
                           f"{np.mean(versus_chosen):+.2f}, "
                           f"- its ACT {np.mean([r['final_success'] - r['act_success'] for r in runs]):+.2f}; lowest "
                           f"evaluation (mean) {lowest:.2f} at {step} env steps against {offline:.2f} after the offline "
                           f"phase (the chosen arm: {_lowest_mean_evaluation(theirs)[0]:.2f} against "
                           f"{np.mean([r['offline_success'] for r in theirs]):.2f}).")  # fmt: skip
    if not rows:
        return []
    return ["## Candidates on the chosen arm, at the seeds past the pilot's", "",
            "The pilot's recipe at the seeds where the chosen arm dipped at 1k env steps, each run beside the "
            "chosen arm's run of the same seed (the same ACT). Columns: after the offline phase / at 1k / lowest "
            "online evaluation / end.", "",
            "| candidate | seed | its ACT | the chosen arm | the candidate |", "| --- | --- | --- | --- | --- |",
            *rows, "", *summary, ""]  # fmt: skip


# under results/campaign/: the chosen arm with 30k online env steps (main_comparison --act_from)
LONGER = "proposals_30k"
LONGER_STEPS = (10_000, 20_000, 30_000)


def longer_budget(results: Path) -> list[str]:
    """The chosen arm with three times the online budget, from the same ACTs as its 10k runs: success at 10k /
    20k / 30k env steps, and the goals at the end, paired with those ACTs."""
    lines = []
    for (noise, task), records in load(results / "campaign" / LONGER).items():
        runs = _runs(records, CHOSEN)
        if not runs:
            continue
        # the ACT records of the very folders these runs started from (the 10k experiment's)
        started_from = {r["act_dir"] for r in runs}
        act_records = read_records(
            results / "campaign" / "proposals" / noise, f"runs/state/act/{task}/seed*.json"
        )
        acts = [r for _, r in act_records if r["run_dir"] in started_from]
        lines += [f"## The pilot's choice at {LONGER_STEPS[-1] // 1000}k env steps: {task}, {noise} demos", "",
                  f"Three times the online env steps and updates, from the ACTs of the {LONGER_STEPS[0] // 1000}k "
                  f"runs as they are (`--act_from`, {acts[0]['updates'] if acts else '-'} updates each): the "
                  "authors' CQN-AS passes ACT only from 20k steps on BiGym. Records: "
                  f"[{LONGER}/{noise}]({LONGER}/{noise}/runs/state/); command: the pilot's, with `--online_steps "
                  f"30000 --records results/campaign/{LONGER}/{noise} --out outputs/experiments/{LONGER}/{noise} "
                  f"--act_from outputs/experiments/proposals/{noise}`.", "",
                  "| seed | its ACT | after the offline phase | lowest online evaluation | "
                  + " | ".join(f"at {t // 1000}k" for t in LONGER_STEPS) + " |",
                  "| --- " * (4 + len(LONGER_STEPS)) + "|"]  # fmt: skip
        for r in runs:
            online = [e["success_rate"] for e in r["curve"] if e["phase"] == "online"]
            at = [_f((_curve_at(r, t) or {}).get("success_rate")) for t in LONGER_STEPS]
            lines.append(f"| {r['seed']} | {r['act_success']:.2f} | {r['offline_success']:.2f} | "
                         f"{min(online):.2f} | " + " | ".join(at) + " |")  # fmt: skip
        lines += ["", *goals([*runs, *acts], CHOSEN)]
    return lines


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def goals(records, method) -> list[str]:
    """Issue 41's goals for `method` on one cell, each met or not with its numbers; every comparison paired by
    seed, the ACT of a seed being the very one its hybrid started from (the act records of the same folders)."""
    runs = _runs(records, method)
    final, offline = (np.array([r[k] for r in runs]) for k in ("final_success", "offline_success"))
    versus_act = paired_difference_interval(final, np.array([r["act_success"] for r in runs]))
    gain = paired_difference_interval(final, offline)
    lowest, lowest_step = _lowest_mean_evaluation(runs)
    lines = [f"Goals, {_seeds(runs)} at {runs[0]['env_steps']} env steps (IQM of the per-seed pairs, 95% exact "
             "bootstrap over seeds):", "",
             f"- hybrid - its own ACT, default modes (hybrid {default_mode_of(runs[0])}, ACT "
             f"{default_mode_of(_act_record(records, runs[0]['seed']))}): "
             f"{_ci(versus_act)} (goal >= +0.10, the interval above 0): {_met(versus_act[0] >= 0.10 and versus_act[1] > 0)};"]  # fmt: skip
    task = runs[0]["task"]
    best = campaign.best_modes(records, task)
    if method in best and "act" in best:
        how, acts = campaign.chosen_on(records, task), {r["seed"]: r for r in _runs(records, "act")}
        (ours, _), (theirs, _) = best[method], best["act"]
        paired = [r for r in runs if modes_of(r) and modes_of(acts.get(r["seed"], {}))]
        d = paired_difference_interval(np.array([modes_of(r)[ours]["success"] for r in paired]),
                                       np.array([modes_of(acts[r["seed"]])[theirs]["success"] for r in paired]))  # fmt: skip
        where = "validation start states" if {how[method], how["act"]} == {"validation"} else "**in-sample**"
        lines.append(f"- the same at each one's best mode (hybrid {ours}, ACT {theirs}, chosen on the {where}; "
                     f"{_seeds(paired)}): {_ci(d)}: {_met(d[0] >= 0.10 and d[1] > 0)};")  # fmt: skip
    lines += [f"- online gain (end - after the offline phase): {_ci(gain)} (goal >= +0.10, the interval above 0): "
              f"{_met(gain[0] >= 0.10 and gain[1] > 0)};",
              f"- lowest evaluation, mean over seeds: {lowest:.2f} at {lowest_step} env steps against "
              f"{offline.mean():.2f} after the offline phase (goal >= {offline.mean() - 0.05:.2f}): "
              f"{_met(lowest >= offline.mean() - 0.05 - 1e-9)}.", ""]  # fmt: skip
    return lines


def report(results: Path) -> list[str]:
    cells = load(results / "campaign")
    any_run = next(r for records in cells.values() for r in records if r["method"] in METHODS)
    lines = [
        "# CQN-AS with ACT as a BC prior (IBRL-style), on the campaign's cells",
        "",
        "Generated by `experiments/bc_prior_report.py` from the records under campaign/ (do not edit by hand).",
        "",
        "The question: a user who already has a LeRobot ACT policy fine-tunes online with the action-sequence "
        "critic choosing, by its Q, between its own greedy sequence and the first K actions of ACT's chunk (acting "
        "and TD target, as IBRL does; `--policy.bc_policy_path`, [docs/usage.md](../../docs/usage.md)). Does it beat "
        "the ACT it started from? Same recipe and budget as the campaign ([README.md](README.md)): CQN-AS K=4, "
        f"{any_run['updates']} updates over {any_run['env_steps']} online env steps, "
        f"{len(any_run['final_successes'])} held-out evaluation episodes. Each run trains its cell's ACT (the "
        "campaign's ACT settings) where it is not on disk; its training counts in the run's wall-clock. Methods: "
        "`cqnas_k4_act_prior` (IBRL's argmax), `cqnas_k4_act_prior_pref` (`--policy.bc_preference=0.01`: ACT's "
        "sequence unless the critic's is better by the demo margin), `cqnas_k4_act_prior_pref_acting` (the same, "
        "acting only). Records: `<noise>/runs/state/cqnas_k4_act_prior*/`; curves and the campaign's tables: "
        "[summary.md](summary.md).",
        "",
        "```bash",
        ".venv/bin/python experiments/campaign.py --seeds 5 --tasks push-v3 pick-place-v3 --noises noisy \\",
        "  --methods act cqnas_k4_act_prior cqnas_k4_act_prior_pref --pass --set policy.use_dueling=false \\",
        "  --set policy.use_distributional=false --set policy.backup=n_step --set policy.n_step=3 \\",
        "  --set policy.critic_target_tau=1.0 --set policy.critic_target_update_freq=100 --set utd_ratio=0.5 \\",
        "  --set policy.padded_steps=mask",
        "```",
        "",
        *status(cells),
        '"Its ACT" is the ACT the hybrid started from (its record\'s `act_success`); "the cell\'s ACT records" are '
        "the campaign's ACT runs of the same seeds, which can be another training of the same seed (next section).",
        "",
    ]
    for (noise, task), records in cells.items():
        lines += [f"## {task}, {noise} demos", "", *run_table(records)]
        for method in METHODS:
            if _runs(records, method):
                lines += method_summary(records, method)
        lines += ["", *early_online(records), *acting_only(records)]
    lines += (
        pilot(results)
        + chosen_at_five_seeds(results)
        + beyond_the_pilot_seeds(results)
        + longer_budget(results)
    )
    lines += ["## The ACTs the hybrids started from", "", *act_retrained(cells), *cost(cells)]
    lines += ["Not in the records (measured on one checkpoint, or by the speed benchmark): why IBRL's plain argmax "
              "rarely takes ACT's sequence, and the cost per update and per acting step: "
              "[bc_prior_notes.md](bc_prior_notes.md)."]  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> list[str]:
    return write_up_main(report, "results/campaign/bc_prior.md", __doc__, argv)


if __name__ == "__main__":
    main()
