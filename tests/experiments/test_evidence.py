"""The evidence in results/: records that mean the same on a clone (no absolute paths), intervals that are the
bootstrap's exact distribution, best execution modes chosen out of sample, comparisons of equal seed sets only,
records that keep what they replace, and write-ups that are exactly what their generators make of the records."""

import itertools
import json
import re

import numpy as np
import pytest

from experiments import bc_prior_report, campaign, record_defaults, reviewers_questions
from experiments.common import ROOT
from experiments.common.files import relative_paths, resolve
from experiments.common.stats import (
    improvement_interval,
    iqm_difference_interval,
    iqm_interval,
    paired_difference_interval,
)
from experiments.record_defaults import missing
from experiments.relativize_records import record_files

RESULTS = ROOT / "results"
ABSOLUTE = re.compile(r"(^|[\s=:'\"(\[,])/[A-Za-z_.]")


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def test_no_record_under_results_holds_an_absolute_path():
    offending = {}
    for path in record_files(RESULTS):
        hits = [s for s in _strings(json.loads(path.read_text())) if "/work/" in s or ABSOLUTE.search(s)]
        if hits:
            offending[str(path.relative_to(ROOT))] = hits[0][:200]
    assert not offending, (
        f"{len(offending)} records hold absolute paths (experiments/relativize_records.py): {offending}"
    )


def test_every_hybrid_record_names_where_its_exploration_noise_went(tmp_path):
    """A record reruns from a clone after a default changed: each hybrid's config and command name the noise
    placement it ran with; an older record is given it by experiments/record_defaults.py, nothing else changes."""
    lacking = [str(p.relative_to(ROOT)) for p in record_files(RESULTS) if missing(json.loads(p.read_text()))]
    assert not lacking, (
        f"{len(lacking)} records lack a setting (experiments/record_defaults.py): {lacking[:5]}"
    )
    old = {"config": {"policy": {"exploration_std": 0.01, "execution": "temporal_ensemble", "bc_policy_path": "a"}},
           "command": "cqnas-train --policy.bc_policy_path=a", "final_success": 0.5}  # fmt: skip
    (tmp_path / "r.json").write_text(json.dumps(old))
    assert record_defaults.rewrite(tmp_path / "r.json") and not record_defaults.rewrite(tmp_path / "r.json")
    new = json.loads((tmp_path / "r.json").read_text())
    assert list(new["config"]["policy"]) == [
        "exploration_std",
        "exploration_noise",
        "execution",
        "bc_policy_path",
    ]
    assert new["config"]["policy"]["exploration_noise"] == "critic_sequence" and new["final_success"] == 0.5
    assert new["command"].endswith(" --policy.exploration_noise=critic_sequence")


def test_paths_under_the_root_become_relative_and_others_stay():
    root = "/x/checkout"
    record = {"run_dir": f"{root}/outputs/a", "n": 0.1, "list": [f"{root}", "/elsewhere/b"],
              "command": f"PYTHONPATH={root}:{root} lerobot-eval --policy.path={root}/outputs/p --o={root}2/q"}  # fmt: skip
    out = relative_paths(record, roots=[root])
    assert out == {"run_dir": "outputs/a", "n": 0.1, "list": [".", "/elsewhere/b"],
                   "command": f"PYTHONPATH=. lerobot-eval --policy.path=outputs/p --o={root}2/q"}  # fmt: skip
    assert resolve("outputs/a") == ROOT / "outputs/a" and str(resolve("/abs/b")) == "/abs/b"


def _brute(stat, *groups):
    """The statistic over every ordered resample of every group, and numpy's percentiles of it."""
    values = [stat(*(g[list(idx)] for g, idx in zip(groups, combo)))
              for combo in itertools.product(*(itertools.product(range(len(g)), repeat=len(g)) for g in groups))]  # fmt: skip
    return np.percentile(values, [2.5, 97.5])


def test_intervals_enumerate_every_bootstrap_resample():
    from scipy.stats import trim_mean

    iqm = lambda x: trim_mean(x, 0.25)  # noqa: E731
    a, b = np.array([0.2, 0.5, 0.45, 0.9]), np.array([0.1, 0.35, 0.3])
    assert iqm_interval(a)[1:] == pytest.approx(_brute(iqm, a))
    assert iqm_difference_interval(a, b)[1:] == pytest.approx(_brute(lambda x, y: iqm(x) - iqm(y), a, b))
    p = lambda x, y: np.mean((x[:, None] > y[None]) + 0.5 * (x[:, None] == y[None]))  # noqa: E731
    assert improvement_interval(a, b)[1:] == pytest.approx(_brute(p, a, b))
    c = np.array([0.3, 0.5, 0.4, 0.7])
    pairs = np.stack([a, c], 1)
    paired = _brute(lambda x: iqm(x[:, 0]) - iqm(x[:, 1]), pairs)
    assert paired_difference_interval(a, c)[1:] == pytest.approx(paired)
    # the campaign's CQN on pick-place-v3 noisy: 2000 fixed draws gave an upper bound of 0.48
    assert iqm_interval(np.array([0.55, 0.35, 0.25, 0.45, 0.30]))[2] == pytest.approx(0.5167, abs=1e-4)


def _record(method, seed, final, modes=None, validation=None, task="push-v3", **extra):
    r = {"setting": "state", "method": method, "label": method, "task": task, "seed": seed, "K": 4, "final_success": final,
         "offline_success": final, "final_successes": [True] * round(20 * final) + [False] * (20 - round(20 * final)),
         **extra}  # fmt: skip
    if modes is not None:
        r["modes"] = {m: {"success": s, "successes": []} for m, s in modes.items()}
    if validation is not None:
        r["modes_validation"] = {m: {"success": s, "successes": []} for m, s in validation.items()}
    return r


def test_the_best_mode_is_chosen_on_the_validation_start_states_only():
    from experiments.common.modes import CQNAS_MODES

    evaluation = {m: 0.5 for m in CQNAS_MODES} | {"first_action": 0.7}  # best on the reported episodes
    validation = {m: 0.5 for m in CQNAS_MODES} | {"open_loop": 0.6}  # best where it is chosen
    records = [_record("cqnas_k4", s, 0.5, evaluation, validation) for s in range(5)]
    assert campaign.best_modes(records, "push-v3")["cqnas_k4"][0] == "open_loop"
    assert campaign.chosen_on(records, "push-v3") == {"cqnas_k4": "validation"}
    records[0].pop("modes_validation")  # one run without validation results: chosen in-sample, and said so
    assert campaign.best_modes(records, "push-v3")["cqnas_k4"][0] == "first_action"
    table = "\n".join(campaign.modes_tables(records, "push-v3"))
    assert "**in-sample**" in table


def test_methods_are_compared_only_on_the_same_seeds():
    records = [_record("cqnas_k4", s, 0.5 + 0.05 * s) for s in range(5)]
    records += [_record("act", s, 0.7) for s in range(5)] + [_record("cqn", s, 0.4) for s in (0, 1)]
    rows = {(c["a"], c["b"]): c for c in campaign.comparisons(records, "push-v3")}
    assert rows["cqnas_k4", "act"]["iqm_diff"] is not None
    assert rows["cqnas_k4", "cqn"]["iqm_diff"] is None and rows["cqnas_k4", "cqn"]["n"] == (5, 2)


def test_the_report_covers_a_task_outside_the_default_two(tmp_path, capsys):
    """issue 40: --tasks reach-v3 trained and recorded, then the report crashed in plot_profiles."""
    records = [_record(m, s, 0.5) for m in ("cqnas_k4", "act") for s in range(2)]
    records = [{**r, "task": "reach-v3"} for r in records]
    campaign.report({"noisy": records}, tmp_path)
    assert (tmp_path / "profiles_noisy.png").is_file() and "## reach-v3, noisy demos" in (
        tmp_path / "summary.md"
    ).read_text()


def test_a_record_replaced_keeps_every_earlier_result():
    from experiments.common.runs import _results_of_policy_on_disk
    from experiments.common.spec import Method, Run

    run = Run("state", Method("act", "ACT", kind="act"), "push-v3", 0)
    first = _record("act", 0, 0.75, command="c", wall_s=10.0)
    again = {**_record("act", 0, 0.8, command="c", wall_s=12.0), "earlier_run": {"final_success": 0.75}}
    again["modes"] = {"ensemble16": {"success": 0.7, "successes": [True] * 14 + [False] * 6}}
    out = _results_of_policy_on_disk(run, again)
    assert out["final_success"] == 0.7 and out["earlier_run"]["final_success"] == 0.8
    assert out["earlier_run"]["earlier_run"] == {"final_success": 0.75} and out["wall_s"] is None
    assert first["final_success"] == 0.75


def test_the_write_ups_are_what_their_generators_make_of_the_records(tmp_path, monkeypatch, capsys):
    """summary.md, reviewers.md and bc_prior.md regenerated from the committed records, byte for byte: every
    number in them is computed from the records (plots left out: the text does not depend on them)."""
    monkeypatch.setattr(campaign, "plot_curves", lambda *a, **k: None)
    monkeypatch.setattr(campaign, "plot_profiles", lambda *a, **k: None)
    campaign.report(campaign.load_records(RESULTS / "campaign"), tmp_path)
    reviewers_questions.main(["--results", str(RESULTS), "--out", str(tmp_path / "reviewers.md")])
    bc_prior_report.main(["--results", str(RESULTS), "--out", str(tmp_path / "bc_prior.md")])
    for name in ("summary.md", "reviewers.md", "bc_prior.md"):
        assert (tmp_path / name).read_text() == (RESULTS / "campaign" / name).read_text(), (
            f"results/campaign/{name} is not what its generator makes of the records: regenerate it"
        )


def test_the_goals_are_reported_met_only_where_the_numbers_meet_them():
    """issue 41's goals for a hybrid at 5 seeds: +0.20 over its own ACT and +0.20 online gain (met), but a dip
    to 0.50 at 1k env steps from 0.60 after the offline phase (not met: the goal is >= 0.55)."""

    def record(method, seed, final, curve=()):
        return {"method": method, "seed": seed, "task": "pick-place-v3", "env_steps": 2000, "final_success": final,
                "offline_success": 0.6, "act_success": 0.6 + 0.01 * seed,
                "curve": [{"phase": "online", "env_step": t, "success_rate": x} for t, x in curve]}  # fmt: skip

    chosen = bc_prior_report.CHOSEN
    records = [record("act", s, 0.6 + 0.01 * s) for s in range(5)]
    records += [record(chosen, s, 0.8 + 0.01 * s, [(1000, 0.5), (2000, 0.8 + 0.01 * s)]) for s in range(5)]
    text = "\n".join(bc_prior_report.goals(records, chosen))
    assert re.search(r"its own ACT, default modes .*: \+0\.20 \[\+0\.20, \+0\.20\] .*: \*\*met\*\*", text)
    assert re.search(r"online gain .*: \+0\.2\d \[.*\] .*: \*\*met\*\*", text)
    assert re.search(r"lowest evaluation, mean over seeds: 0\.50 at 1000 .*>= 0\.55\): \*\*not met\*\*", text)
    records = [r if r["method"] == "act" else {**r, "final_success": 0.65} for r in records]
    text = "\n".join(bc_prior_report.goals(records, chosen))
    assert "default modes" in text and text.count("**not met**") == 3  # +0.05 - ACT, +0.05 gain, the dip


def _write_record(results, folder, method, seed, record, task="pick-place-v3", noise="noisy"):
    """A crafted run record at results/campaign/<folder>/<noise>/runs/state/<method>/<task>/seed<seed>.json."""
    path = results / "campaign" / folder / noise / "runs" / "state" / method / task / f"seed{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"method": method, "seed": seed, "task": task, **record}))


def test_the_longer_budget_reads_its_runs_at_10k_20k_30k_and_pairs_them_with_the_10k_runs_acts(tmp_path):
    """bc_prior.md's 30k section: each seed's success at 10k / 20k / 30k env steps from its own curve, and the
    goals at the end against the ACT records of the 10k experiment (the ACTs these runs started from)."""
    chosen = bc_prior_report.CHOSEN
    for s in range(3):
        act_dir = f"outputs/experiments/proposals/noisy/runs/state/act/pick-place-v3/seed{s}"
        act = {"final_success": 0.6, "offline_success": 0.6, "updates": 5300, "run_dir": act_dir}
        _write_record(tmp_path, "proposals", "act", s, act)
        curve = [{"phase": "offline", "env_step": 0, "success_rate": 0.6}]
        curve += [{"phase": "online", "env_step": t, "success_rate": 0.5 + 0.1 * t / 10_000 + 0.01 * s}
                  for t in range(10_000, 30_001, 10_000)]  # fmt: skip
        hybrid = {"env_steps": 30_000, "offline_success": 0.6, "final_success": curve[-1]["success_rate"],
                  "act_success": 0.6, "act_dir": act_dir, "curve": curve}  # fmt: skip
        _write_record(tmp_path, bc_prior_report.LONGER, chosen, s, hybrid)
    text = "\n".join(bc_prior_report.longer_budget(tmp_path))
    assert "at 30k env steps: pick-place-v3, noisy demos" in text and "5300 updates each" in text
    # seed, ACT, after offline, lowest, at 10k, 20k, 30k
    assert "| 2 | 0.60 | 0.60 | 0.62 | 0.62 | 0.72 | 0.82 |" in text
    assert re.search(r"seeds 0-2 at 30000 env steps", text)
    assert re.search(r"its own ACT, default modes .*: \+0\.21 \[\+0\.20, \+0\.22\] .*: \*\*met\*\*", text)
    assert re.search(r"lowest evaluation, mean over seeds: 0\.61 at 10000 .*>= 0\.55\): \*\*met\*\*", text)


def test_candidates_past_the_pilot_seeds_sit_beside_the_chosen_arm_of_the_same_seed(tmp_path):
    """bc_prior.md's section on the chosen arm's candidates at the seeds past the pilot's: each seed's levels
    beside the chosen arm's of that seed, the pilot's seeds left to the pilot's table."""
    chosen, candidate = bc_prior_report.CHOSEN, bc_prior_report.ON_THE_CHOSEN_ARM[1]

    def write(method, seed, levels):
        offline, at1k, end = levels
        curve = [{"phase": "offline", "env_step": 0, "success_rate": offline}]
        curve += [
            {"phase": "online", "env_step": t, "success_rate": x} for t, x in ((1000, at1k), (2000, end))
        ]
        _write_record(tmp_path, "proposals", method, seed, {"act_success": 0.75, "offline_success": offline,
                                                             "final_success": end, "curve": curve})  # fmt: skip

    write(chosen, 3, (0.75, 0.55, 0.75))
    write(candidate, 3, (0.75, 0.80, 0.85))
    write(chosen, 4, (0.65, 0.45, 0.65))
    write(candidate, 4, (0.75, 0.70, 0.75))
    write(candidate, 0, (0.0, 0.0, 0.0))  # a pilot seed: not in this section
    text = "\n".join(bc_prior_report.beyond_the_pilot_seeds(tmp_path))
    assert "| 3 | 0.75 | 0.75 / 0.55 / 0.55 / 0.75 | 0.75 / 0.80 / 0.80 / 0.85 |" in text
    assert "| 4 | 0.75 | 0.65 / 0.45 / 0.45 / 0.65 | 0.75 / 0.70 / 0.70 / 0.75 |" in text
    assert "| 0 |" not in text
    assert (
        "(seeds 3, 4): end - the chosen arm's +0.10, - its ACT +0.05; lowest evaluation (mean) 0.75 at 1000"
        in text
    )
    assert "against 0.75 after the offline phase (the chosen arm: 0.50 against 0.70)" in text


def test_the_chosen_arm_is_also_reported_at_the_seeds_the_pilot_did_not_see(tmp_path):
    """The pilot chose the arm on its seeds: the 5-seed section also gives the goals at the other seeds alone,
    so the estimate is free of that selection (+0.30 at the pilot's seeds, +0.00 at the others)."""
    chosen = bc_prior_report.CHOSEN
    for s in range(5):
        final = 0.9 if s in bc_prior_report.PILOT_SEEDS else 0.6
        curve = [{"phase": "online", "env_step": 1000, "success_rate": 0.6}]
        common = {"env_steps": 1000, "offline_success": 0.6, "final_successes": [True]}
        _write_record(tmp_path, "proposals", "act", s, {**common, "final_success": 0.6})
        _write_record(tmp_path, "proposals", chosen, s,
                      {**common, "final_success": final, "act_success": 0.6, "curve": curve})  # fmt: skip
    text = "\n".join(bc_prior_report.chosen_at_five_seeds(tmp_path))
    everywhere, unseen = text.split("The same at the seeds the pilot did not see")
    assert "Goals, seeds 0-4" in everywhere and "Goals, seeds 2-4" in unseen
    assert re.search(r"its own ACT, default modes .*: \+0\.00 \[\+0\.00, \+0\.00\]", unseen)
    assert not re.search(r"its own ACT, default modes .*: \+0\.00 \[", everywhere)
