"""Main comparison on the noisy Meta-World suite: CQN-AS (K=16, K=4) vs the CQN baseline (the authors' CQN
critic: no GRU) vs the CQN-AS K=1 ablation (the action-sequence critic with one step) vs behaviour cloning
with LeRobot's ACT, same datasets, same budget, same held-out evaluation seeds.

    .venv/bin/python experiments/main_comparison.py --seeds 5 --out outputs/experiments/main_comparison
    .venv/bin/python experiments/main_comparison.py --seeds 2 --offline_steps 200 --online_steps 300 \
        --eval_episodes 10 --pixel_tasks none --set policy.hidden_dim=128      # a small CPU budget

State runs on every --tasks task, pixel runs (84x84 corner2 + 4-dim hand state) on --pixel_tasks.
CQN-AS / CQN: cqnas-train, offline then online; final success = the online phase's final evaluation.
ACT: `lerobot-train --policy.type=act` on the successful demos of the same dataset, as many updates as
CQN-AS makes (offline + online) at the same samples per update (2 x batch), evaluated with `lerobot-eval`
on the same env and seeds. State-only ACT: see experiments/baselines/act_state_env (LeRobot's ACT needs an image or
observation.environment_state, so the state is given as both).
"""

from __future__ import annotations

from pathlib import Path

from experiments import common
from experiments.common import Method, Run
from experiments.common.bc_prior import check_act_from

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 5
TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
PIXEL_TASKS = ["drawer-open-v3"]  # "none": skip the pixel setting
NOISE = "noisy"
OFFLINE_STEPS = 300  # gradient updates on the demos
ONLINE_STEPS = 1500  # env steps, one update each
EVAL_EPISODES = 10
DATASET_EPISODES = 20
# The campaign's hybrids and the pilot's other arms explore IBRL's way: noise on the critic's own sequence only
IBRL_NOISE = {"policy.exploration_noise": "critic_sequence"}
METHODS = [
    Method("cqnas_k16", "CQN-AS K=16", overrides={"policy.action_sequence": 16}),
    Method("cqnas_k4", "CQN-AS K=4", overrides={"policy.action_sequence": 4}),
    Method("cqn", "CQN", overrides={"policy.action_sequence": 1, "policy.critic": "cqn"}),  # the baseline
    Method("cqnas_k1", "CQN-AS K=1 (no action sequence)", overrides={"policy.action_sequence": 1}),
    Method("act", "ACT (BC, LeRobot)", kind="act"),
    # IBRL-style: the cell's ACT proposes, the critic chooses (acting and TD target); and without the target
    Method(
        "cqnas_k4_act_prior",
        "CQN-AS K=4 + ACT prior",
        kind="act_prior",
        overrides={**IBRL_NOISE, "policy.action_sequence": 4},
    ),
    Method(
        "cqnas_k4_act_prior_acting",
        "CQN-AS K=4 + ACT prior, acting only (no bootstrap proposal)",
        kind="act_prior",
        overrides={**IBRL_NOISE, "policy.action_sequence": 4, "policy.bc_in_target": False},
    ),
    Method(  # ACT's sequence kept unless the critic's own is better by more than the demo margin (bc_margin)
        "cqnas_k4_act_prior_pref",
        "CQN-AS K=4 + ACT prior, preference 0.01 (the demo margin)",
        kind="act_prior",
        overrides={**IBRL_NOISE, "policy.action_sequence": 4, "policy.bc_preference": 0.01},
    ),
    # Several candidates per state, each scored by the critic (acting and target), and a BC-only warm-up
    Method(
        "cqnas_k4_act_prior_pref_perturb6",
        "CQN-AS K=4 + ACT prior, preference 0.01, 6 perturbed ACT chunks (std 0.1): 8 candidates",
        kind="act_prior",
        overrides={
            **IBRL_NOISE,
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.bc_perturbations": 6,
            "policy.bc_perturbation_std": 0.1,
        },
    ),
    Method(
        "cqnas_k4_act_prior_pref_box0.2",
        "CQN-AS K=4 + ACT prior, preference 0.01, the critic's search in a box of +-0.2 around ACT's chunk",
        kind="act_prior",
        overrides={
            **IBRL_NOISE,
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.bc_box_radius": 0.2,
        },
    ),
    Method(
        "cqnas_k4_act_prior_pref_bconly2000",
        "CQN-AS K=4 + ACT prior, preference 0.01, ACT alone for the first 2000 online env steps",
        kind="act_prior",
        overrides={
            **IBRL_NOISE,
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "bc_only_steps": 2000,
        },
    ),
    Method(  # Cal-QL's calibration: the critic's best bin not valued above the demos' Monte-Carlo return
        "cqnas_k4_act_prior_pref_calql",
        "CQN-AS K=4 + ACT prior, preference 0.01, Cal-QL's calibrated push-down (weight 1)",
        kind="act_prior",
        overrides={
            **IBRL_NOISE,
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.calql_weight": 1.0,
        },
    ),
    Method(  # the noise on the executed action, as plain CQN-AS: "+ ACT prior" then changes one thing
        "cqnas_k4_act_prior_pref_noise_executed",
        "CQN-AS K=4 + ACT prior, preference 0.01, exploration noise on the executed action",
        kind="act_prior",
        overrides={
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.exploration_noise": "executed",
        },
    ),
    Method(  # the BC-only warm-up on the chosen arm: the critic may override ACT once it has 2000 steps of its data
        "cqnas_k4_act_prior_pref_noise_executed_bconly2000",
        "CQN-AS K=4 + ACT prior, preference 0.01, noise on the executed action, ACT alone for the first 2000 env steps",
        kind="act_prior",
        overrides={
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.exploration_noise": "executed",
            "bc_only_steps": 2000,
        },
    ),
    Method(  # IBRL's ensemble minimum on the chosen arm: the lower of two critics' scores picks the candidate
        "cqnas_k4_act_prior_pref_noise_executed_min2",
        "CQN-AS K=4 + ACT prior, preference 0.01, noise on the executed action, minimum of 2 critics' scores",
        kind="act_prior",
        overrides={
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.exploration_noise": "executed",
            "policy.choice_critics": 2,
        },
    ),
    Method(
        "cqnas_k4_act_prior_pref_acting",
        "CQN-AS K=4 + ACT prior, preference 0.01, acting only (no bootstrap proposal)",
        kind="act_prior",
        overrides={
            **IBRL_NOISE,
            "policy.action_sequence": 4,
            "policy.bc_preference": 0.01,
            "policy.bc_in_target": False,
        },
    ),
]
# LeRobot's ACT, CPU-sized (defaults: dim 512, ff 3200, 4+4 layers, 40M parameters: ~6 s/update here),
# no pretrained backbone (no network), chunk 16 with ACT's temporal ensembling (0.01), as CQN-AS K=16.
ACT = {
    "policy.pretrained_backbone_weights": "null",
    "policy.chunk_size": 16,
    "policy.n_action_steps": 1,
    "policy.temporal_ensemble_coeff": 0.01,
    "policy.dim_model": 128,
    "policy.dim_feedforward": 512,
    "policy.n_heads": 4,
    "policy.n_encoder_layers": 2,
    "policy.n_vae_encoder_layers": 2,
    "policy.optimizer_lr": 1e-4,  # ACT's 1e-5 is for 100k updates; these budgets are a few hundred
}


def extra_args(parser):
    parser.add_argument("--pixel_tasks", nargs="+", default=PIXEL_TASKS, help="tasks with pixels; 'none'")
    parser.add_argument("--noise", default=NOISE, help="dataset noise preset")
    common.add_act_args(parser)
    parser.add_argument(
        "--act_from", type=Path, default=None, metavar="OUT",
        help="the BC-prior runs start from the finished ACT of the same task / noise / seed under this "
        "experiment's --out, as it is (its own updates), e.g. a 30k-step budget from the 10k runs' ACTs",
    )  # fmt: skip


def plan(argv: list[str] | None = None) -> tuple:
    """(the parsed arguments, the runs in launch order: seed-major): what main() executes in this process,
    and what experiments/campaign.py --launcher=submitit submits as one job per run."""
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/main_comparison",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    args.act_config = ACT
    methods = common.select_methods(METHODS, args.methods)
    pixel_tasks = [t for t in args.pixel_tasks if t.lower() != "none"]
    settings = [("state", "state", args.tasks), ("pixels", "pixels", pixel_tasks)]
    runs = [
        Run(setting, m, task, seed, obs=obs, noise=args.noise)
        for seed in args.seed_list
        for setting, obs, tasks in settings
        for task in tasks
        for m in methods
    ]
    check_act_from(args, runs)
    return args, runs


def main(argv: list[str] | None = None) -> list[dict]:
    args, runs = plan(argv)
    notes = (
        f"Datasets: `{args.noise}` noise. ACT: `lerobot-train --policy.type=act` with {ACT}, trained on the "
        "successful episodes for offline_steps + online_steps updates at batch 2 x batch_size, evaluated by "
        "`lerobot-eval` (state: `--env.type=cqnas_metaworld_envstate` from experiments/baselines/act_state_env, the "
        "project's env with the state also given as observation.environment_state, which LeRobot's ACT "
        "needs without images). ACT is offline-only: its offline and final success are the same evaluation."
    )
    return common.execute_and_report(
        args, runs, "main_comparison", "Main comparison (noisy Meta-World)",
        f"{args.noise} demos, tasks: {args.tasks}", notes,
    )  # fmt: skip


if __name__ == "__main__":
    main()
