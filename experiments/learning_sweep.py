"""Learning per update at small budgets: why the critic hardly leaves its initialisation, and what moves it.

One CQN-AS K=4 state run per setting on the same noisy dataset, seeds and budget; each setting changes one
thing from the CPU state preset (policies/demo_state.json + experiments/common.CPU_STATE: C51 + dueling,
lr 5e-5, one-step backup, Polyak 0.02 every update, critic_lambda 0.1, one update per env step, acting with
the target critic, replay uniform over episodes then frames: the authors' choices), plus the
paper's state recipe (its humanoid runs: no dueling, scalar Q with MSE, n-step 3, hard target copy every
100 updates, one update every 2 env steps). The record of each run keeps the TD loss and mean Q at the
first and last logged update, so the table shows how far the critic moved besides the success rate.

    .venv/bin/python experiments/learning_sweep.py --seeds 2 --out outputs/experiments/learning_sweep
    .venv/bin/python experiments/learning_sweep.py --seeds 1 --methods base lr3e-4 recipe --tasks push-v3
"""

from __future__ import annotations

from experiments import common
from experiments.common import Method, Run

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 2
TASKS = ["push-v3"]
NOISE = "noisy"
OFFLINE_STEPS = 300
ONLINE_STEPS = 1000
EVAL_EPISODES = 20
EVAL_FREQ = 250  # env steps: each run is a short learning curve
DATASET_EPISODES = 20
K = {"policy.action_sequence": 4}
# The paper's state recipe (humanoid): no dueling, scalar Q + MSE, n-step 3, hard copy every 100 updates,
# one update every 2 env steps. Its hidden size (1024) is scaled to the CPU preset's 128 like the others.
RECIPE = {
    "policy.use_dueling": False, "policy.use_distributional": False, "policy.backup": "n_step",
    "policy.n_step": 3, "policy.critic_target_tau": 1.0, "policy.critic_target_update_freq": 100,
    "utd_ratio": 0.5,
}  # fmt: skip
METHODS = [
    Method("base", "C51 + dueling, lr 5e-5 (the preset)", overrides=K),
    Method("recipe", "paper state recipe (MSE, 3-step, hard/100, UTD 0.5)", overrides={**K, **RECIPE}),
    Method(
        "recipe_lr3e-4", "paper state recipe, lr 3e-4", overrides={**K, **RECIPE, "policy.optimizer_lr": 3e-4}
    ),
    Method("lr1e-4", "lr 1e-4", overrides={**K, "policy.optimizer_lr": 1e-4}),
    Method("lr3e-4", "lr 3e-4", overrides={**K, "policy.optimizer_lr": 3e-4}),
    Method("nstep3", "3-step backup", overrides={**K, "policy.backup": "n_step", "policy.n_step": 3}),
    Method("lambda1", "critic_lambda 1.0", overrides={**K, "policy.critic_lambda": 1.0}),
    Method(
        "hard100",
        "hard target copy / 100",
        overrides={**K, "policy.critic_target_tau": 1.0, "policy.critic_target_update_freq": 100},
    ),  # fmt: skip
    Method("utd2", "2 updates per env step", overrides={**K, "utd_ratio": 2.0}),
    Method("act_online", "acting with the online critic", overrides={**K, "policy.acting_critic": "online"}),
    Method("frames", "replay uniform over frames", overrides={**K, "replay_sampling": "frames"}),
    # The campaign's recipe with each of the authors' choices undone, against the recipe's own seeds.
    Method(
        "recipe_act_online",
        "paper state recipe, acting with the online critic",
        overrides={**K, **RECIPE, "policy.acting_critic": "online"},
    ),
    Method(
        "recipe_frames",
        "paper state recipe, replay uniform over frames",
        overrides={**K, **RECIPE, "replay_sampling": "frames"},
    ),
]


def extra_args(parser):
    parser.add_argument("--noise", default=NOISE, help="dataset noise preset")


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/learning_sweep",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    if args.eval_freq == 0:
        args.eval_freq = EVAL_FREQ
    runs = [
        Run("state K=4", m, task, seed, obs="state", noise=args.noise)
        for seed in args.seed_list
        for task in args.tasks
        for m in common.select_methods(METHODS, args.methods)
    ]
    return common.execute_and_report(
        args, runs, "learning_sweep", f"Learning per update ({args.noise} demos)",
        f"CQN-AS K=4, {args.noise} demos", notes=critic_notes,
    )  # fmt: skip


def critic_notes(results: list[dict], rows: list[dict]) -> str:
    """How far the critic moved: each row gets the mean TD loss and Q(s, a) of its runs at their first and
    last logged update (also in results.json), and the notes show them as a table."""
    moved = [
        "| method | TD loss, first logged update | TD loss, last | mean Q(s, a), last |",
        "| --- | --- | --- | --- |",
    ]
    for row in rows:
        mine = [r for r in results if r["method"] == row["method"] and r.get("td_loss_first") is not None]
        for key in ("td_loss_first", "td_loss_last", "q_mean_last"):
            row[key] = sum(r[key] for r in mine) / len(mine) if mine else None
        moved.append(
            f"| {row['label']} | "
            + " | ".join(common.fmt(row[k], 3) for k in ("td_loss_first", "td_loss_last", "q_mean_last"))
            + " |"
        )
    return (
        "How far the critic moved (means over the runs; the TD loss is the C51 cross-entropy, or "
        "0.5 x squared error for the MSE recipe, so compare within a kind):\n\n" + "\n".join(moved)
    )


if __name__ == "__main__":
    main()
