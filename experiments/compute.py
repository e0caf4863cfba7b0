"""Compute: updates/s and wall-clock per run of each method of the main comparison, on this machine.

1. Micro-benchmark: one update (forward, backward, AdamW, Polyak) on a random batch of the runs' size, with
   bench/update_speed.py (make_config / time_updates) for CQN-AS / CQN, and the same loop for LeRobot's ACT.
2. Real runs: wall-clock per run and updates/s from each run folder's metrics.jsonl (cqnas-train) or the
   lerobot-train log (ACT): runs of its own (--seeds, --tasks), or read from earlier experiments' results
   with --results_from (no training).

    .venv/bin/python experiments/compute.py --seeds 1 --tasks push-v3 --out outputs/experiments/compute
    .venv/bin/python experiments/compute.py --results_from outputs/experiments/main_comparison
"""

from __future__ import annotations

import functools
import importlib.util
import json
import sys
from pathlib import Path

from experiments import common, main_comparison
from experiments.common import Run

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 1
TASKS = ["push-v3"]
METHODS = main_comparison.METHODS  # CQN-AS K=16, K=4, CQN, ACT
ACT = main_comparison.ACT
OFFLINE_STEPS = 300
ONLINE_STEPS = 300
EVAL_EPISODES = 5
DATASET_EPISODES = 20
BENCH_REPEATS = 5  # timed updates per method (after one warm-up)
STATE_DIM, ACTION_DIM = 39, 4


def extra_args(parser):
    parser.add_argument("--results_from", nargs="+", type=Path, default=None,
                        help="experiment --out folders to read runs from instead of training")  # fmt: skip
    parser.add_argument("--bench_repeats", type=int, default=BENCH_REPEATS)
    parser.add_argument("--bench_pixels", action="store_true", help="also benchmark the pixel preset")
    common.add_act_args(parser)


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/compute",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    args.act_config = ACT
    methods = common.select_methods(METHODS, args.methods)
    common.launch.stop_on_sigterm()
    bench_path = args.out / "bench.json"
    bench = json.loads(bench_path.read_text()) if bench_path.exists() else []
    done = {(b["obs"], b["method"]) for b in bench}
    for obs in ["state", "pixels"] if args.bench_pixels else ["state"]:
        for m in methods:
            if (obs, m.name) not in done:
                bench.append(benchmark(args, m, obs))
                common.write_json(bench_path, bench)
                b = bench[-1]
                print(f"[bench] {obs} {m.label}: {b['s_per_update']:.3f} s/update (batch {b['batch']})")
    if args.results_from:
        results = []
        for folder in args.results_from:
            for _, r in common.run_records(folder):
                if r["method"] in {m.name for m in methods} and r.get("wall_s") is not None:
                    results.append(r)
        order = [m.name for m in methods]
        results.sort(key=lambda r: (r["setting"], order.index(r["method"]), r["task"], r["seed"]))
    else:
        runs = [
            Run("state", m, task, seed) for seed in args.seed_list for task in args.tasks for m in methods
        ]
        results = common.execute(args, runs)
    rows = common.summarize(results)
    bench_md = "\n".join(
        ["| observation | method | batch (samples) | s / update | updates/s | parameters |",
         "| --- | --- | --- | --- | --- | --- |"]
        + [f"| {b['obs']} | {b['label']} | {b['batch']} | {b['s_per_update']:.3f} | "
           f"{1 / b['s_per_update']:.2f} | {b['params']:,} |" for b in bench]
    )  # fmt: skip
    tables = (
        "Micro-benchmark (one update on a random batch, torch threads: 1):\n\n" + bench_md
        + "\n\nReal runs" + (f" (from {[str(f) for f in args.results_from]})" if args.results_from else "")
        + ":\n\n" + common.markdown_table(rows)
    )  # fmt: skip
    notes = (
        "Samples per update: CQN-AS / CQN draw batch_size from all data plus batch_size demos; ACT is given "
        "the same total (2 x batch_size). ACT's in-run updates/s: 1 / (updt_s + data_s) of lerobot-train's "
        "log; its wall-clock includes lerobot-eval (which also renders up to 10 evaluation videos)."
    )
    common.write_report(args, "compute", "compute.py", "Compute per method", results, rows, notes,
                        tables=tables, extra={"bench": bench})  # fmt: skip
    plot(bench, rows, args.out / "compute.png")
    print((args.out / "summary.md").read_text())
    return rows


def policy_options(args, m, obs: str) -> tuple[dict, int]:
    """The CQNASConfig fields and the batch size a cqnas-train run of method m would use."""
    o = common.OBSERVATIONS[obs]
    cfg = json.loads((common.ROOT / o.train_config).read_text())
    merged = {f"policy.{k}": v for k, v in cfg["policy"].items()}
    merged.update({**o.train_args, **m.overrides, **args.set_dict})
    skip = {"type", "device", "push_to_hub", "repo_id"}
    policy = {k.split(".", 1)[1]: v for k, v in merged.items() if k.startswith("policy.")}
    policy = {k: _parse(v) for k, v in policy.items() if k not in skip}
    batch = int(merged.get("batch_size", cfg.get("batch_size", 256)))
    return policy, batch


def _parse(value):
    if isinstance(value, str):
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    return value


def benchmark(args, m, obs: str) -> dict:
    import torch

    torch.set_num_threads(1)
    if m.kind == "act":
        return {"obs": obs, "method": m.name, "label": m.label, **time_act(args, m, obs)}
    bench = _bench_script("update_speed")
    make_config, time_updates = bench.make_config, bench.time_updates

    policy, batch = policy_options(args, m, obs)
    pixels = obs == "pixels"
    size = int(policy.pop("image_size", 84))
    cfg = make_config(policy, 4 if pixels else STATE_DIM, ACTION_DIM, int(pixels), size)
    seconds, gflop = time_updates(cfg, 2 * batch, args.bench_repeats)
    from cqnas_lerobot.policy import CQNASPolicy

    params = sum(p.numel() for p in CQNASPolicy(cfg).get_optim_params())
    return {"obs": obs, "method": m.name, "label": m.label, "batch": 2 * batch, "s_per_update": seconds,
            "gflop_per_update": gflop, "params": params, "config": policy}  # fmt: skip


@functools.cache
def _bench_script(name: str):
    """bench/<name>.py as a module: bench/ is a folder of scripts, not an installed package."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", common.ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def time_act(args, m, obs: str) -> dict:
    """One ACT update (forward with the VAE, backward, AdamW) at the size train_act gives lerobot-train."""
    import time

    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    options = {**ACT, **common.parse_overrides(args.act_overrides)}
    _, batch = policy_options(args, m, obs)
    batch = int(options.pop("batch_size", 2 * batch))
    kwargs = {k.split(".", 1)[1]: _parse(v) for k, v in options.items() if k.startswith("policy.")}
    kwargs["pretrained_backbone_weights"] = None
    state = 4 if obs == "pixels" else STATE_DIM
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (state,))}
    if obs == "pixels":
        inputs["observation.images.corner2"] = PolicyFeature(FeatureType.VISUAL, (3, 84, 84))
    else:
        inputs["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (STATE_DIM,))
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))}
    cfg = ACTConfig(device="cpu", input_features=inputs, output_features=outputs, **kwargs)
    policy = ACTPolicy(cfg).train()
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    k = cfg.chunk_size
    data = {key: torch.randn(batch, *ft.shape) for key, ft in inputs.items()}
    data.update(
        action=torch.randn(batch, k, ACTION_DIM), action_is_pad=torch.zeros(batch, k, dtype=torch.bool)
    )

    def step():
        loss, _ = policy.forward(data)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()
    t = time.perf_counter()
    for _ in range(args.bench_repeats):
        step()
    seconds = (time.perf_counter() - t) / args.bench_repeats
    params = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    return {"batch": batch, "s_per_update": seconds, "params": params, "config": kwargs}


def plot(bench, rows, path):
    import numpy as np

    with common.figure(path, ncols=2) as (_, (ax, ax_wall)):
        labels = list(dict.fromkeys(b["label"] for b in bench))
        xs = np.arange(len(labels))
        state = [next((1 / b["s_per_update"] for b in bench if b["label"] == lb and b["obs"] == "state"), 0)
                 for lb in labels]  # fmt: skip
        in_run = [next((r["updates_per_s"] or 0 for r in rows if r["label"] == lb), 0) for lb in labels]
        ax.bar(xs - 0.2, state, 0.4, label="micro-benchmark (state)")
        ax.bar(xs + 0.2, in_run, 0.4, label="in the runs (offline phase)")
        ax.set_xticks(xs, labels, rotation=20, fontsize=7)
        ax.set_ylabel("updates / s")
        ax.legend(fontsize=7)
        walls = [next((r["wall_s_per_run"] or 0 for r in rows if r["label"] == lb), 0) for lb in labels]
        ax_wall.bar(xs, walls, 0.6, color="C2")
        ax_wall.set_xticks(xs, labels, rotation=20, fontsize=7)
        ax_wall.set_ylabel("wall-clock per run (s)")


if __name__ == "__main__":
    main()
