"""Offline -> online on gym-aloha transfer-cube from pixels: what does the online phase add to the demos?

Per seed, on the same noisy 20-episode dataset (cqnas-datagen --config_path=datasets_cfg/
aloha_transfer_cube_noisy.yaml: the scripted bimanual expert replayed in joint space through the 'noisy'
human-like noise model; 84x84 top camera + 14-dim joints, LeRobot's aloha layout):

- cqnas_online: policies/transfer_cube_pixels.json, OFFLINE_STEPS updates on the demos, then ONLINE_STEPS
  env steps in --env.type=cqnas_aloha (one update each), evaluated every EVAL_FREQ steps: a learning curve;
- cqnas_offline_only: the same config for as many updates on the demos only (the control at equal updates);
- act: LeRobot's ACT (the BC reference) by lerobot-train on the same demos for the same number of updates,
  evaluated by lerobot-eval on the same env and held-out seeds;
- lerobot_eval_aloha: the cqnas_online export evaluated by lerobot-eval in LeRobot's own env
  (--env.type=aloha, gym-aloha as shipped: 480x640 renders inside every step, about 2 steps/s on this
  CPU, hence few episodes; the policy's preprocessor resizes the camera to 84x84).

    .venv/bin/python experiments/aloha_transfer_cube.py --records results/experiments/aloha_transfer_cube
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from experiments import common, main_comparison
from experiments.common import Method, Run
from experiments.common.act import cqnas_updates

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 1
TASK = "transfer_cube"
OBS = "aloha_pixels"
OFFLINE_STEPS = 300  # updates on the demos
ONLINE_STEPS = 800  # env steps (two 400-step episodes), one update each (the preset's utd_ratio 1)
EVAL_FREQ = 400
EVAL_EPISODES = 10  # held-out cube placements (reset seeds from common.EVAL_SEED)
LEROBOT_ALOHA_EPISODES = 3  # lerobot-eval --env.type=aloha: ~200 s per 400-step episode here
ACT_BATCH = 16  # resnet18 on one CPU core: ~2 s / update at CQN-AS's 2 x 64 samples
METHODS = [
    Method("cqnas_online", "CQN-AS K=4, offline -> online"),
    Method("cqnas_offline_only", "CQN-AS K=4, offline only (equal updates)"),
    Method("act", "ACT (BC, LeRobot)", kind="act"),
]
EXPORT_CHECK = Method("lerobot_eval_aloha", "CQN-AS online export, lerobot-eval --env.type=aloha")


def extra_args(parser):
    parser.add_argument("--lerobot_aloha_episodes", type=int, default=LEROBOT_ALOHA_EPISODES)
    common.add_act_args(parser)


def train(args, run: Run, run_dir: Path) -> dict:
    if run.method.name == "cqnas_offline_only":  # the updates the online run makes, all on the demos
        updates = cqnas_updates(args, run)
        return common.train_cqnas(args, run, run_dir, extra={"offline_steps": updates, "online_steps": 0})
    if run.method.name == "lerobot_eval_aloha":
        return eval_export_in_lerobot_aloha(args, run, run_dir)
    if run.method.kind == "act":
        return common.train_act(args, run, run_dir)
    return common.train_cqnas(args, run, run_dir)


def eval_export_in_lerobot_aloha(args, run: Run, run_dir: Path) -> dict:
    online = Run("aloha_pixels", METHODS[0], run.task, run.seed, obs=run.obs, noise=run.noise)
    trained = json.loads(common.run_paths(args.out, online)[0].read_text())
    train_cfg = json.loads((common.resolve(trained["policy_dir"]) / "train_config.json").read_text())
    options = {
        "policy.path": common.resolve(trained["policy_dir"]), "policy.device": "cpu", "env.type": "aloha",
        "env.task": "AlohaTransferCube-v0", "env.episode_length": train_cfg["env"]["episode_length"],
        "eval.n_episodes": args.lerobot_aloha_episodes,
        "eval.batch_size": 1, "eval.use_async_envs": False, "seed": common.EVAL_SEED,
        "output_dir": run_dir,
    }  # fmt: skip
    eval_args = common.flags(options)
    log = run_dir.with_name(run_dir.name + ".log")
    wall = common.launch.run_tool("lerobot-eval", eval_args, log, args.inprocess)
    info = json.loads((run_dir / "eval_info.json").read_text())
    success = info["overall"]["pc_success"] / 100.0
    return {
        "offline_success": None, "final_success": success, "trained_final_success": trained["final_success"],
        "final_successes": [bool(s) for t in info.get("per_task", []) for s in t["metrics"].get("successes", [])],
        "updates": trained["updates"], "env_steps": trained["env_steps"], "wall_s": wall,
        "command": shlex.join(["lerobot-eval", *eval_args]), "policy_dir": trained["policy_dir"],
    }  # fmt: skip


def plot_curves(results: list[dict], path: Path, eval_episodes: int) -> None:
    """Success vs gradient updates: the online run's curve, the offline-only control's, ACT's end point."""
    with common.figure(path, size=(6.0, 3.6)) as (_, [ax]):
        for r in results:
            if r["method"] == "act":
                ax.scatter([r["updates"]], [r["final_success"]], marker="*", s=90, label=r["label"], zorder=3)
            elif r.get("curve"):
                xs = [e["update"] for e in r["curve"]]
                ax.plot(xs, [e["success_rate"] for e in r["curve"]], marker="o", label=r["label"])
        online = next((r for r in results if r["method"] == "cqnas_online"), None)
        if online:
            ax.axvline(online["updates"] - online["env_steps"], color="0.6", ls=":", lw=1)
        ax.set_xlabel("gradient updates (online run: offline | online, dotted line)")
        ax.set_ylabel(f"success rate ({eval_episodes} held-out episodes)")
        ax.set_ylim(-0.03, 1.03)
        ax.set_title("gym-aloha transfer-cube, pixels, noisy demos", fontsize=9)
        ax.legend(fontsize=7)


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=[TASK], offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/aloha_transfer_cube", extra=extra_args,
        argv=argv,
    )  # fmt: skip
    args.eval_freq = args.eval_freq or EVAL_FREQ
    args.act_config = main_comparison.ACT  # CPU-sized, no pretrained backbone (no network), chunk 16
    if not any(o.startswith("batch_size=") for o in args.act_overrides):
        args.act_overrides.append(f"batch_size={ACT_BATCH}")
    methods = common.select_methods(METHODS, args.methods)
    runs = [Run("aloha_pixels", m, task, seed, obs=OBS) for seed in args.seed_list for task in args.tasks
            for m in methods]  # fmt: skip
    if any(m.name == "cqnas_online" for m in methods) and args.lerobot_aloha_episodes > 0:
        runs += [Run("lerobot_eval", EXPORT_CHECK, t, s, obs=OBS) for s in args.seed_list for t in args.tasks]
    results = common.execute(args, runs, train_fn=train)
    trained = [r for r in results if r["setting"] == "aloha_pixels"]
    rows = common.summarize(trained)
    notes = (
        f"ACT: `lerobot-train --policy.type=act` with {main_comparison.ACT}, batch {ACT_BATCH}, evaluated by "
        "`lerobot-eval --env.type=cqnas_aloha` (the env cqnas-train evaluates on). "
        + "".join(
            f"lerobot-eval --env.type=aloha on the online export: {r['final_success']:.2f} over "
            f"{len(r.get('final_successes') or [])} episodes (cqnas-train's own evaluation: "
            f"{r['trained_final_success']:.2f}); `{r['command']}`. "
            for r in results
            if r["setting"] == "lerobot_eval"
        )
    )
    common.write_report(args, "aloha_transfer_cube", "aloha_transfer_cube.py",
                        "Offline -> online on gym-aloha transfer-cube (pixels)", results, rows, notes)  # fmt: skip
    plot_curves(trained, args.out / "aloha_transfer_cube.png", args.eval_episodes)
    print((args.out / "summary.md").read_text())
    return rows


if __name__ == "__main__":
    main()
