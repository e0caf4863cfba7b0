"""summary.md's execution-mode tables from run records: each method at its default and at its best mode (the
best chosen per method over the seeds), CQN's one mode read from its final evaluation."""

import numpy as np

from cqnas_lerobot.stats import iqm
from experiments import campaign
from experiments.common.modes import ACT_MODES, CQNAS_MODES

TASK = "push-v3"


def _record(method, seed, k, final, modes=None):
    record = {"method": method, "label": method, "task": TASK, "seed": seed, "K": k, "final_success": final,
              "final_successes": [True] * round(20 * final) + [False] * (20 - round(20 * final))}  # fmt: skip
    if modes is not None:
        record["modes"] = {m: {"success": s, "successes": []} for m, s in modes.items()}
    return record


def test_each_method_at_its_default_and_at_its_best_mode():
    rng = np.random.default_rng(0)
    records, cqnas, act, cqn = [], [], [], []
    for seed in range(5):
        te, first = rng.integers(8, 13) / 20, rng.integers(10, 17) / 20  # first action better on average
        cqnas.append((te, first))
        modes = {m: te for m in CQNAS_MODES} | {"first_action": first}
        records.append(_record("cqnas_k4", seed, 4, te, modes))
        ensemble, open4 = rng.integers(12, 16) / 20, rng.integers(13, 18) / 20
        act.append((ensemble, open4))
        modes = {m: ensemble for m in ACT_MODES} | {"open_loop4": open4}
        records.append(_record("act", seed, None, ensemble, modes))
        cqn.append(rng.integers(6, 14) / 20)
        records.append(_record("cqn", seed, 1, cqn[-1]))  # no per-mode results: K=1 has one mode
    records.append(_record("cqnas_k16", 0, 16, 0.5))  # K=16 without modes: not in the mode tables

    best = campaign.best_modes(records, TASK)
    assert best["cqnas_k4"] == ("first_action", list(CQNAS_MODES))
    assert best["act"] == ("open_loop4", list(ACT_MODES))
    assert best["cqn"] == ("first_action", ["first_action"]) and "cqnas_k16" not in best

    table = campaign.modes_tables(records, TASK)
    rows = {tuple(c.strip() for c in row.split("|")[1:3]): row for row in table}
    cqnas_default, cqnas_best = np.array(cqnas).T  # te_m0.01, first_action
    act_default, act_best = np.array(act).T  # ensemble16, open_loop4
    expected = {("cqnas_k4", "act"): (cqnas_default, act_default, cqnas_best, act_best),
                ("cqnas_k4", "cqn"): (cqnas_default, np.array(cqn), cqnas_best, np.array(cqn))}  # fmt: skip
    for pair, (default_a, default_b, best_a, best_b) in expected.items():
        cells = rows[pair].split("|")
        assert cells[3].strip() == "5 + 5"
        assert cells[4].strip().startswith(f"{iqm(default_a) - iqm(default_b):+.2f} [")
        assert cells[5].strip().startswith(f"{iqm(best_a) - iqm(best_b):+.2f} [")


def test_reviewers_questions_report_reads_the_record_folders(tmp_path):
    """experiments/reviewers_questions.py: each question's groups from their record folders, the 3-step cell
    read from the campaign's K=4 records, a group short of 5 seeds (or not run) said as such and compared only at
    5 + 5."""
    from experiments import reviewers_questions
    from experiments.common import write_json

    rng = np.random.default_rng(1)
    three = rng.integers(10, 18, 5) / 20
    one = rng.integers(8, 16, 3) / 20
    for seed, s in enumerate(three):
        write_json(tmp_path / f"campaign/noisy/runs/state/cqnas_k4/{TASK}/seed{seed}.json",
                   _record("cqnas_k4", seed, 4, s))  # fmt: skip
    chunked = rng.integers(8, 16, 5) / 20
    for seed, s in enumerate(one):
        write_json(tmp_path / f"campaign_backups/runs/K=4/one_step/{TASK}/seed{seed}.json",
                   _record("one_step", seed, 4, s))  # fmt: skip
    for seed, s in enumerate(chunked):
        write_json(tmp_path / f"campaign_backups/runs/K=4/chunked/{TASK}/seed{seed}.json",
                   _record("chunked", seed, 4, s))  # fmt: skip
    out = tmp_path / "reviewers.md"
    reviewers_questions.main(["--results", str(tmp_path), "--out", str(out)])
    text = out.read_text()
    push_backups = text.split(f"{TASK}:")[1].split("pick-place-v3:")[0]
    cells = {row.split("|")[1].strip(): [c.strip() for c in row.split("|")[2:-1]]
             for row in push_backups.splitlines() if row.startswith("| ")}  # fmt: skip
    assert cells["one-step"][0::2] == ["3 of 5", "not compared: 3 + 5 seeds (needs 5 + 5)"]
    assert cells["chunked (the sum over the K=4 steps)"][2].startswith(f"{iqm(chunked) - iqm(three):+.2f} [")
    assert cells["3-step (the recipe; the campaign's K=4)"][0::2] == ["5", "reference"]
    assert "| clean | CQN | 0 of 5 | not run | - |" in text
