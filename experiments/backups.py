"""Backups: the critic's TD target for an action sequence. one_step (the paper: r_t + gamma Q(s_{t+1})),
n_step (the n-step sum, bootstrap from s_{t+n}) and chunked (the sum over the K steps, bootstrap from
s_{t+K}, as Q-chunking), all with CQN-AS at the same K on the noisy state suite.

    .venv/bin/python experiments/backups.py --seeds 5 --out outputs/experiments/backups
"""

from __future__ import annotations

from experiments import common
from experiments.common import Method, Run

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 5
TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
CQNAS_K = 4
N_STEP = 3
NOISE = "noisy"
OFFLINE_STEPS = 300
ONLINE_STEPS = 1500
EVAL_EPISODES = 10
DATASET_EPISODES = 20


def methods(k: int) -> list[Method]:
    seq = {"policy.action_sequence": k}
    return [
        Method("one_step", "one-step", overrides={**seq, "policy.backup": "one_step"}),
        Method(
            f"n_step{N_STEP}",
            f"{N_STEP}-step",
            overrides={**seq, "policy.backup": "n_step", "policy.n_step": N_STEP},
        ),  # fmt: skip
        Method("chunked", f"chunked ({k}-step)", overrides={**seq, "policy.backup": "chunked"}),
    ]


def extra_args(parser):
    parser.add_argument("--cqnas_k", type=int, default=CQNAS_K, help="CQN-AS action sequence K")
    parser.add_argument("--noise", default=NOISE)


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/backups",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    setting = f"K={args.cqnas_k}"
    runs = [
        Run(setting, m, task, seed, obs="state", noise=args.noise)
        for seed in args.seed_list
        for task in args.tasks
        for m in common.select_methods(methods(args.cqnas_k), args.methods)
    ]
    return common.execute_and_report(
        args, runs, "backups", f"Backups of CQN-AS ({setting}, {args.noise} demos)",
        f"CQN-AS {setting}, {args.noise} demos",
    )  # fmt: skip


if __name__ == "__main__":
    main()
