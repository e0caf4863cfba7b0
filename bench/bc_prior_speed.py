"""What a BC prior (IBRL-style: LeRobot's ACT proposes, the critic chooses) costs CQN-AS on this machine.

    python bench/bc_prior_speed.py             # the campaign's state setting (obs 39, D 4, K 4, h128, batch 64+64)
    python bench/bc_prior_speed.py --repeats 15

Rows, each timed in blocks that alternate with the plain CQN-AS it is compared with (the CPU model changes
between machines, so only the ratios carry over): one update (forward with the TD target, backward, AdamW) where
the bootstrap also scores the BC prior's candidates at s'; one acting step (select_action, one env) where ACT
proposes and every candidate is scored (and ACT's chunk alone, the part of it that is ACT); and proposing for
stored frames (once per demo frame at load, once per online frame when its episode is stored). Columns: the
hybrid with 2 candidates (the critic's greedy sequence and ACT's chunk), with 8 (+ 6 perturbed copies of the
chunk) and with 3 (+ the critic's search in a box around the chunk: one more greedy search); Cal-QL's
calibration on the 2-candidate hybrid; the 2-candidate hybrid choosing by the minimum of 2 critics' scores
(IBRL's ensemble minimum: one more critic to update and to score with); and a stochastic prior, LeRobot's
Diffusion Policy with a CPU-sized UNet (down dims 64 / 128 / 256, horizon 16, 10 DDIM steps), best-of-4
(4 chunks per state, 5 candidates). ACT is the campaign's (dim 128, ff 512, 2 + 1 layers, chunk 16).
"""

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot.policies.act.configuration_act import ACTConfig  # noqa: E402
from lerobot.policies.act.modeling_act import ACTPolicy  # noqa: E402
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig  # noqa: E402
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy  # noqa: E402
from lerobot.policies.factory import make_pre_post_processors  # noqa: E402

from cqnas_lerobot import batch_layout as bl  # noqa: E402
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy  # noqa: E402
from cqnas_lerobot.policy.bc_prior import raw_key  # noqa: E402

STATE_DIM, ACTION_DIM, BATCH = 39, 4, 128  # 64 from all data + 64 demos, the campaign's
RECIPE = dict(frame_stack=1, action_sequence=4, hidden_dim=128, feature_dim=64, use_dueling=False,
              use_distributional=False, backup="n_step", n_step=3, critic_target_tau=1.0,
              critic_target_update_freq=100)  # fmt: skip
ACT = dict(chunk_size=16, n_action_steps=1, temporal_ensemble_coeff=0.01, dim_model=128, dim_feedforward=512,
           n_heads=4, n_encoder_layers=2, n_vae_encoder_layers=2, pretrained_backbone_weights=None)  # fmt: skip
DIFFUSION = dict(n_obs_steps=1, horizon=16, n_action_steps=4, drop_n_last_frames=1, down_dims=(64, 128, 256),
                 diffusion_step_embed_dim=64, noise_scheduler_type="DDIM", num_train_timesteps=100,
                 num_inference_steps=10, pretrained_backbone_weights=None)  # fmt: skip
ENV_STATE = "observation.environment_state"
FRAMES = 1024  # stored frames proposed for, in batches of 512


def stats() -> dict:
    vec = lambda d, lo, hi: {"min": np.full(d, lo, np.float32), "max": np.full(d, hi, np.float32),  # noqa: E731
                             "mean": np.zeros(d, np.float32), "std": np.ones(d, np.float32)}  # fmt: skip
    return {
        bl.ACTION: vec(ACTION_DIM, -1, 1),
        bl.OBS_STATE: vec(STATE_DIM, -3, 3),
        ENV_STATE: vec(STATE_DIM, -3, 3),
    }


def write_prior(folder: Path, config_class, policy_class, settings: dict) -> Path:
    """A BC policy folder (LeRobot's layout: weights, config, processors) reading the state twice, as the
    campaign's state-only ACT does."""
    cfg = config_class(input_features={bl.OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
                                       ENV_STATE: PolicyFeature(FeatureType.ENV, (STATE_DIM,))},
                       output_features={bl.ACTION: PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
                       device="cpu", **settings)  # fmt: skip
    policy_class(cfg).save_pretrained(folder)
    for processor in make_pre_post_processors(cfg, dataset_stats=stats()):
        processor.save_pretrained(folder)
    return folder


VARIANTS = {  # column -> (the BC prior, its options); None: plain CQN-AS
    "plain CQN-AS K=4": None,
    "+ ACT prior, 2 candidates": ("act", {}),
    "8 candidates (6 perturbed)": ("act", {"bc_perturbations": 6}),
    "3 candidates (box 0.2)": ("act", {"bc_box_radius": 0.2}),
    "2 candidates + Cal-QL": ("act", {"calql_weight": 1.0}),
    "2 candidates, min of 2 critics": ("act", {"choice_critics": 2}),
    "Diffusion prior, best-of-4": ("diffusion", {"bc_samples": 4}),
}
# the column whose policy times its prior alone (its chunks per acting step, its proposals per stored frame)
PRIOR_COLUMN = {"act": "+ ACT prior, 2 candidates", "diffusion": "Diffusion prior, best-of-4"}


def policy(prior_dir: Path | None, **options) -> CQNASPolicy:
    prior = (
        dict(bc_policy_path=str(prior_dir), bc_input_aliases=[f"{ENV_STATE}={bl.OBS_STATE}"])
        if prior_dir
        else {}
    )
    prior |= options
    cfg = CQNASConfig(device="cpu", input_features={bl.OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE_DIM,))},
                      output_features={bl.ACTION: PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
                      **RECIPE, **prior)  # fmt: skip
    return CQNASPolicy(cfg, dataset_stats=stats())


def batch(p: CQNASPolicy, with_proposal: bool) -> dict:
    t, k = 1 + p.config.horizon, p.config.action_sequence
    out = {bl.OBS_STATE: torch.randn(BATCH, t, STATE_DIM), bl.ACTION: torch.rand(BATCH, k, ACTION_DIM) * 2 - 1,
           bl.REWARD: (torch.rand(BATCH, p.config.horizon) > 0.9).float(), bl.DEMO: torch.arange(BATCH) >= 64}  # fmt: skip
    if with_proposal:  # cqnas-train's replay: the stored proposals at s' (raw units)
        out[bl.BC_PROPOSAL] = (
            torch.rand(BATCH, p.config.bc_samples, k, ACTION_DIM) * 2 - 1
        )  # [N, samples, K, D]
    if p.config.calql_weight > 0:  # the replay's Monte-Carlo return of each sample
        out[bl.MC_RETURN] = torch.rand(BATCH)
    return out


def seconds(fn, repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def update_steps(p: CQNASPolicy, per: int):
    """`per` updates of policy p: forward with the TD target, backward, AdamW."""
    opt = torch.optim.AdamW(p.get_optim_params(), lr=5e-5)
    b = batch(p, p.bc is not None)

    def step():
        for _ in range(per):
            loss, _ = p.train()(b)
            opt.zero_grad()
            loss.backward()
            opt.step()

    return step


def acting_steps(p: CQNASPolicy, per: int):
    """`per` acting steps of policy p on one env's observation."""
    obs = {bl.OBS_STATE: torch.randn(1, STATE_DIM)}
    if p.bc is not None:
        obs[raw_key(bl.OBS_STATE)] = obs[bl.OBS_STATE]

    def step():
        for _ in range(per):
            p.eval().select_action(obs)

    return step


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=9, help="timed block pairs per row (medians shown)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        priors = {"act": write_prior(Path(tmp) / "act", ACTConfig, ACTPolicy, ACT),
                  "diffusion": write_prior(Path(tmp) / "diffusion", DiffusionConfig, DiffusionPolicy, DIFFUSION)}  # fmt: skip
        policies = [policy(None) if v is None else policy(priors[v[0]], **v[1]) for v in VARIANTS.values()]

        rows = []
        for name, make, per in (("update (batch 64 + 64)", update_steps, 20),
                                ("acting step (1 env)", acting_steps, 100)):  # fmt: skip
            steps = [make(p, per) for p in policies]
            for step in steps:  # warm-up
                step()
            # the variants' blocks alternate, so a load change on a shared machine hits all alike; each
            # ratio is the median of the per-round ratios to plain CQN-AS
            rounds = [[seconds(step, 1, warmup=0) / per * 1e3 for step in steps] for _ in range(args.repeats)]
            ms = [float(np.median(col)) for col in zip(*rounds)]
            ratios = [float(np.median([r[i] / r[0] for r in rounds])) for i in range(1, len(steps))]
            rows.append((name, ms, ratios))
        frames = {bl.OBS_STATE: np.random.default_rng(0).normal(size=(FRAMES, STATE_DIM)).astype(np.float32)}
        one = {bl.OBS_STATE: frames[bl.OBS_STATE][:1]}
        per_frame, chunk = {}, {}
        for name, n in (("act", 100), ("diffusion", 10)):  # calls per timing: a Diffusion chunk is ~70x ACT's
            p = policies[list(VARIANTS).index(PRIOR_COLUMN[name])]
            per_frame[name] = (
                seconds(lambda p=p: p.bc.raw_proposals(frames), args.repeats, warmup=1) / FRAMES * 1e3
            )
            chunk[name] = seconds(lambda p=p: p.bc.raw_proposals(one), args.repeats * n) * 1e3
    print(f"BC prior cost: {platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{args.threads} thread(s), median of {args.repeats} alternating rounds; ms (ratio to plain)\n")  # fmt: skip
    names = list(VARIANTS)
    print(f"| what | {' | '.join(names)} |")
    print("| --- |" + " --- |" * len(names))
    for name, ms, ratios in rows:
        cells = [f"{ms[0]:.2f}"] + [f"{m:.2f} ({r:.2f}x)" for m, r in zip(ms[1:], ratios, strict=True)]
        print(f"| {name} | {' | '.join(cells)} |")
    prior_of = {column: name for name, column in PRIOR_COLUMN.items()}
    for what, unit, fmt in (("chunks alone (all its samples), per acting step (1 env)", chunk, ".2f"),
                            ("proposal per stored frame (batches of 512)", per_frame, ".3f")):  # fmt: skip
        cells = [format(unit[prior_of[c]], fmt) if c in prior_of else "-" for c in names]
        print(f"| the prior's {what} | {' | '.join(cells)} |")


if __name__ == "__main__":
    sys.exit(main())
