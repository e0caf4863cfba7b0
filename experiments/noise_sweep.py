"""Noise sweep: CQN-AS vs the CQN baseline (the authors' CQN critic) on clean / noisy / very_noisy demonstrations, and the gap between them
as the operator noise grows (IQM(CQN-AS) - IQM(CQN) with a 95% stratified bootstrap CI).

    .venv/bin/python experiments/noise_sweep.py --seeds 5 --out outputs/experiments/noise_sweep
    .venv/bin/python experiments/noise_sweep.py --cqnas_k 16      # CQN-AS with K=16 instead of 4

Datasets: cqnas-datagen with --noise=<level> (datasets_cfg/README.md: very_noisy keeps few successes, e.g.
push-v3 15% of 20 episodes, so keep --dataset_episodes >= 20 there: a dataset needs one success).
"""

from __future__ import annotations

from experiments import common
from experiments.common import Method, Run

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 5
TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
NOISES = ["clean", "noisy", "very_noisy"]
CQNAS_K = 4  # the state preset's K (CPU cost grows with K); --cqnas_k 16 for the paper's pixel K
OFFLINE_STEPS = 300
ONLINE_STEPS = 1500
EVAL_EPISODES = 10
DATASET_EPISODES = 20


def methods(k: int) -> list[Method]:
    return [
        Method(f"cqnas_k{k}", f"CQN-AS K={k}", overrides={"policy.action_sequence": k}),
        Method("cqn", "CQN", overrides={"policy.action_sequence": 1, "policy.critic": "cqn"}),
    ]


def extra_args(parser):
    parser.add_argument("--noises", nargs="+", default=NOISES, help="cqnas-datagen noise presets")
    parser.add_argument("--cqnas_k", type=int, default=CQNAS_K, help="CQN-AS action sequence K")


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/noise_sweep",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    cqnas, cqn = methods(args.cqnas_k)
    runs = [
        Run(noise, m, task, seed, obs="state", noise=noise)
        for seed in args.seed_list
        for noise in args.noises
        for task in args.tasks
        for m in common.select_methods([cqnas, cqn], args.methods)
    ]
    results = common.execute(args, runs)
    rows = common.summarize(results)
    gaps = []
    for noise in args.noises:
        a = [r for r in results if r["setting"] == noise and r["method"] == cqnas.name]
        b = [r for r in results if r["setting"] == noise and r["method"] == cqn.name]
        gap = common.iqm_gap_ci(a, b)
        demos = sorted({(r["task"], r["dataset"]["success_rate"]) for r in a + b})
        gaps.append({"noise": noise, "gap": gap[0], "ci": [gap[1], gap[2]], "n": [len(a), len(b)],
                     "dataset_success": {t: s for t, s in demos}})  # fmt: skip
    fmt = common.fmt
    gap_md = "\n".join(
        [f"| noise | IQM({cqnas.label}) - IQM({cqn.label}) [95% CI] | runs | dataset success per task |",
         "| --- | --- | --- | --- |"]
        + [f"| {g['noise']} | {fmt(g['gap'])} [{fmt(g['ci'][0])}, {fmt(g['ci'][1])}] | "
           f"{g['n'][0]} + {g['n'][1]} | {g['dataset_success']} |" for g in gaps]
    )  # fmt: skip
    tables = common.markdown_table(rows, "noise") + "\n\nGap between the two as the noise grows:\n\n" + gap_md
    common.write_report(args, "noise_sweep", "noise_sweep.py", "Noise sweep: CQN-AS vs CQN", results, rows,
                        tables=tables, extra={"gaps": gaps})  # fmt: skip
    plot(rows, gaps, args.noises, args.out / "noise_sweep.png", cqnas.label, cqn.label)
    print((args.out / "summary.md").read_text())
    return rows


def plot(rows, gaps, noises, path, label_a, label_b):
    with common.figure(path, ncols=2) as (_, (ax, ax_gap)):
        for j, label in enumerate((label_a, label_b)):
            rs = [next((r for r in rows if r["setting"] == n and r["label"] == label), None) for n in noises]
            idx = [i for i, r in enumerate(rs) if r is not None]
            ys = [rs[i]["iqm_final"] for i in idx]
            lo = [max(0.0, y - rs[i]["final_ci"][0]) for i, y in zip(idx, ys)]
            hi = [max(0.0, rs[i]["final_ci"][1] - y) for i, y in zip(idx, ys)]
            xs = [i + (j - 0.5) * 0.08 for i in idx]  # side by side, so the CIs do not hide each other
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=label)
        ax.set_xticks(range(len(noises)), noises)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("IQM final success (95% CI)")
        ax.legend(fontsize=8)
        ys = [g["gap"] for g in gaps]
        lo = [max(0.0, g["gap"] - g["ci"][0]) for g in gaps]
        hi = [max(0.0, g["ci"][1] - g["gap"]) for g in gaps]
        ax_gap.errorbar(range(len(gaps)), ys, yerr=[lo, hi], marker="o", capsize=3, color="C2")
        ax_gap.axhline(0, color="gray", lw=0.8)
        ax_gap.set_xticks(range(len(gaps)), [g["noise"] for g in gaps])
        ax_gap.set_ylabel(f"IQM gap: {label_a} - {label_b}")


if __name__ == "__main__":
    main()
