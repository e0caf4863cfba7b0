"""Compare committed run records: IQM final success [95% CI] of each group, and the IQM difference and the
probability of improvement of the first group over each other one (rliable, cqnas_lerobot.stats). A group
is a folder of seed*.json run records (one method on one task), e.g. the learning sweep's table:

    .venv/bin/python experiments/compare_records.py \
        "results/campaign_recipe_pilot/noisy/runs/state/cqnas_k4/push-v3" \
        "results/experiments/learning_sweep/runs/state K=4/recipe_act_online/push-v3" \
        "results/experiments/learning_sweep/runs/state K=4/recipe_frames/push-v3"
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cqnas_lerobot.analysis.campaign_records import read_records
from cqnas_lerobot.stats import iqm_difference_ci, probability_of_improvement_ci, stratified_bootstrap_ci


def scores(folder: Path) -> tuple[list[int], np.ndarray]:
    records = [record for _, record in read_records(folder)]
    if not records:
        raise SystemExit(f"compare_records: no seed*.json run records in {folder}")
    return [r["seed"] for r in records], np.array([r["final_success"] for r in records])


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", type=Path, help="record folders; the first is the reference")
    args = p.parse_args(argv)
    groups = [(folder, *scores(folder)) for folder in args.folders]
    ref = groups[0][2]
    rows = []
    print(
        "| records | seeds | final success | IQM [95% CI] | first - this: IQM difference [95% CI] | P(first better) [95% CI] |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for i, (folder, seeds, s) in enumerate(groups):
        row = {"folder": str(folder), "seeds": seeds, "final": s.tolist(), "iqm": stratified_bootstrap_ci(s)}
        if i:
            row["diff"], row["p_improve"] = iqm_difference_ci(ref, s), probability_of_improvement_ci(ref, s)
        rows.append(row)
        iqm, low, high = row["iqm"]
        vs = "- | -"
        if i:
            (d, dl, dh), (pi, pl, ph) = row["diff"], row["p_improve"]
            vs = f"{d:+.2f} [{dl:+.2f}, {dh:+.2f}] | {pi:.2f} [{pl:.2f}, {ph:.2f}]"
        print(f"| {folder} | {','.join(map(str, seeds))} | {' / '.join(f'{x:.2f}' for x in s)} | "
              f"{iqm:.2f} [{low:.2f}, {high:.2f}] | {vs} |")  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
