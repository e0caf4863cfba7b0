"""Update and acting speed of CQN-AS and of the CQN baseline (critic="cqn": no GRU, K = 1) on this machine.

    python bench/update_speed.py            # paper-size pixel + state configs, small configs, acting latency
    python bench/update_speed.py --quick    # small configs and acting only (about a minute)
    python bench/update_speed.py --repeats 2 --bf16   # bfloat16 autocast as well as float32
    python bench/update_speed.py --quick --compile --threads 1   # + torch.compile rows (eager vs compiled)

One update = forward (TD target with greedy action at s', online + target critic) + backward + AdamW step
+ Polyak target update, on a random batch in the batch_layout format. Reference numbers from the authors'
code (the issue's, measured on a 2-core CPU of this pool): pixel 12.4 s (CQN-AS) / 5.1 s (CQN), state 0.72 s
/ 12.7 ms, act 14-26 ms. The CPU model differs between machines of the pool, so every row also shows the
work (matmul/conv GFLOP per update, counted by torch's FlopCounterMode) against this CPU's matmul peak
measured in the same run: the share of the peak an update reaches, and the fastest any implementation of
the same math could be here (work / peak).
"""

import argparse
import os
import platform
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402

from cqnas_lerobot import batch_layout as bl  # noqa: E402
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy  # noqa: E402

# name: (config kwargs, batch size, state dim, action dim, cameras, image size, authors' s/update)
PIXEL = dict(frame_stack=4, action_sequence=16, hidden_dim=512)
STATE = dict(frame_stack=1, action_sequence=4, hidden_dim=1024, use_dueling=False, use_distributional=False,
             backup="n_step", n_step=3)  # fmt: skip
SETTINGS = {
    "pixel paper (1x84px, S4 K16 B512 D4)": (PIXEL, 512, 8, 4, 1, 84, 12.4),
    "state paper (obs64 D19 K4 B128 h1024)": (STATE, 128, 64, 19, 0, 84, 0.72),
    "pixel small (1x64px, S2 K4 B64 h128)": (
        dict(frame_stack=2, action_sequence=4, hidden_dim=128),
        64,
        8,
        4,
        1,
        64,
        None,
    ),
    "state small (obs16 D4 K4 B128 h256)": (dict(STATE, hidden_dim=256), 128, 16, 4, 0, 84, None),
}
# The state CPU presets (policies/push_state.json and its paper-recipe variant: obs 39, D 4, batch 64 + 64).
CPU_STATE = dict(frame_stack=1, action_sequence=4, hidden_dim=128, feature_dim=64)
CPU_PRESETS = {
    "state CPU preset (obs39 D4 K4 B128 h128, C51 dueling)": (CPU_STATE, 128, 39, 4, 0, 84, None),
    "state CPU paper recipe (obs39 D4 K4 B128 h128, MSE 3-step)": (
        dict(CPU_STATE, use_dueling=False, use_distributional=False, backup="n_step", n_step=3),
        128, 39, 4, 0, 84, None,
    ),
}  # fmt: skip
AUTHORS_CQN = {"pixel paper (1x84px, S4 K16 B512 D4)": 5.1, "state paper (obs64 D19 K4 B128 h1024)": 0.0127}


def make_config(kwargs, state_dim, action_dim, cameras, image_size, **extra) -> CQNASConfig:
    inputs = {bl.OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))}
    for c in range(cameras):
        inputs[f"{bl.OBS_IMAGES_PREFIX}cam{c}"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(3, image_size, image_size)
        )
    return CQNASConfig(
        device="cpu", image_size=image_size, input_features=inputs,
        output_features={bl.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))},
        **{**kwargs, **extra},
    )  # fmt: skip


def make_batch(cfg: CQNASConfig, n: int) -> dict:
    s, h, k = cfg.frame_stack, cfg.horizon, cfg.action_sequence
    d_s, d_a = cfg.input_features[bl.OBS_STATE].shape[0], cfg.action_feature.shape[0]
    batch = {
        bl.OBS_STATE: torch.randn(n, s + h, d_s),
        bl.OBS_STATE + bl.PAD_SUFFIX: torch.zeros(n, s + h, dtype=torch.bool),
        bl.ACTION: torch.rand(n, k, d_a) * 2 - 1,
        bl.ACTION + bl.PAD_SUFFIX: torch.zeros(n, k, dtype=torch.bool),
        bl.REWARD: torch.rand(n, h),
        bl.REWARD + bl.PAD_SUFFIX: torch.zeros(n, h, dtype=torch.bool),
        bl.DEMO: torch.arange(n) < n // 2,  # 256 demo-buffer + 256 replay samples at the paper's size
    }
    for key, ft in cfg.image_features.items():
        batch[key] = torch.randint(0, 256, (n, s + h, *ft.shape), dtype=torch.uint8)
    return batch


def update_step(cfg: CQNASConfig, n: int):
    """One update on a fixed random batch: forward (TD target, demo losses) + backward + AdamW + target."""
    policy = CQNASPolicy(cfg).train()
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    batch = make_batch(cfg, n)

    def step():
        loss, _ = policy.forward(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        policy.update()

    return step


def time_updates(cfg: CQNASConfig, n: int, repeats: int) -> tuple[float, float]:
    """(seconds per update, GFLOP per update); the warm-up update is the one whose FLOPs are counted."""
    from torch.utils.flop_counter import FlopCounterMode

    step = update_step(cfg, n)
    with FlopCounterMode(display=False) as counter:
        step()  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        step()
    return (time.perf_counter() - t) / repeats, counter.get_total_flops() / 1e9


def time_compiled_updates(cfg: CQNASConfig, n: int, repeats: int) -> tuple[float, float]:
    """(seconds per update, seconds of the first call: compilation) with policy.use_torch_compile."""
    cfg.use_torch_compile = True
    step = update_step(cfg, n)
    t = time.perf_counter()
    step()
    compile_s = time.perf_counter() - t
    step()  # a recompile, if any, happens here
    t = time.perf_counter()
    for _ in range(repeats):
        step()
    return (time.perf_counter() - t) / repeats, compile_s


def matmul_peak_gflops(repeats: int = 10) -> float:
    """fp32 GEMM throughput at the critic's shapes (rows x 1024 @ 1024 x 3072, the GRU's input projection)."""
    a, b = torch.randn(1536, 1024), torch.randn(1024, 3072)
    for _ in range(3):
        a @ b
    t = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * 1536 * 1024 * 3072 * repeats / (time.perf_counter() - t) / 1e9


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def time_act(cfg: CQNASConfig, repeats: int) -> float:
    policy = CQNASPolicy(cfg).eval()
    batch = make_batch(cfg, 1)
    obs = {
        k: v[:, 0] for k, v in batch.items() if k.startswith("observation") and not k.endswith(bl.PAD_SUFFIX)
    }
    for _ in range(3):
        policy.select_action(obs)
    t = time.perf_counter()
    for _ in range(repeats):
        policy.select_action(obs)
    return (time.perf_counter() - t) / repeats


def fmt(seconds: float) -> str:
    return f"{seconds * 1e3:.1f} ms" if seconds < 1 else f"{seconds:.2f} s"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="small configs and acting only")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed updates per setting (after one warm-up)"
    )
    parser.add_argument("--act-repeats", type=int, default=50)
    parser.add_argument("--bf16", action="store_true", help="also time bfloat16 autocast")
    parser.add_argument("--only-bf16", action="store_true", help="time bfloat16 autocast only")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd updates")
    parser.add_argument("--no-pixel-paper", action="store_true", help="skip the slowest row (minutes here)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    precisions = [True] if args.only_bf16 else [False, True] if args.bf16 else [False]
    peak = matmul_peak_gflops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {cpu_name()}, "
          f"fp32 matmul peak {peak:.1f} GFLOP/s (measured now)")  # fmt: skip
    print("| setting | precision | CQN-AS s/update | updates/s | GFLOP/update | share of matmul peak "
          "| floor here (work / peak) | CQN s/update | CQN-AS / CQN: time (work) | authors CQN-AS "
          "| speed-up vs authors |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (kw, n, d_s, d_a, cams, size, ref) in {**SETTINGS, **CPU_PRESETS}.items():
        if (args.quick and ref is not None) or (args.no_pixel_paper and name.startswith("pixel paper")):
            continue
        for bf16 in precisions:
            cfg = make_config(kw, d_s, d_a, cams, size, use_bf16_autocast=bf16)
            t_as, work = time_updates(cfg, n, args.repeats)
            cqn = make_config(
                kw, d_s, d_a, cams, size, use_bf16_autocast=bf16, action_sequence=1, critic="cqn"
            )
            t_cqn, work_cqn = time_updates(cqn, n, args.repeats)
            authors = f"{fmt(ref)} (CQN {fmt(AUTHORS_CQN[name])})" if ref else "-"
            speedup = f"{ref / t_as:.2f}x" if ref else "-"
            print(f"| {name} | {'bf16' if bf16 else 'fp32'} | {fmt(t_as)} | {1 / t_as:.2f} | {work:.1f} | "
                  f"{work / t_as / peak:.0%} | {fmt(work / peak)} | {fmt(t_cqn)} | "
                  f"{t_as / t_cqn:.2f} ({work / work_cqn:.2f}) | {authors} | {speedup} |", flush=True)  # fmt: skip
    if args.compile:
        print()
        print("| setting | eager s/update | compiled s/update | compiled updates/s | speed-up | first call "
              "(compilation) |")  # fmt: skip
        print("| --- | --- | --- | --- | --- | --- |")
        for name, (kw, n, d_s, d_a, cams, size, ref) in {**SETTINGS, **CPU_PRESETS}.items():
            if (args.quick and ref is not None) or (args.no_pixel_paper and name.startswith("pixel paper")):
                continue
            t_eager, _ = time_updates(make_config(kw, d_s, d_a, cams, size), n, args.repeats)
            t_comp, first = time_compiled_updates(make_config(kw, d_s, d_a, cams, size), n, args.repeats)
            print(f"| {name} | {fmt(t_eager)} | {fmt(t_comp)} | {1 / t_comp:.2f} | {t_eager / t_comp:.2f}x | "
                  f"{first:.0f} s |", flush=True)  # fmt: skip
    print()
    print("| acting (batch 1, temporal ensemble) | precision | select_action |")
    print("| --- | --- | --- |")
    cpu = dict(frame_stack=1, action_sequence=4, hidden_dim=128, feature_dim=64)  # policies/demo_state.json
    acts = {
        "state paper (obs64 D19 K4 h1024)": (STATE, 64, 19, 0, 84),
        "pixel paper (1x84px S4 K16 h512 D4)": (PIXEL, 8, 4, 1, 84),
        "state CPU preset (obs39 D4 K4 h128, dueling C51)": (cpu, 39, 4, 0, 84),
        "pixel CPU preset (1x84px S2 K4 h128, dueling C51)": (dict(cpu, frame_stack=2), 4, 4, 1, 84),
    }
    for name, (kw, d_s, d_a, cams, size) in acts.items():
        for bf16 in precisions:
            cfg = make_config(kw, d_s, d_a, cams, size, use_bf16_autocast=bf16)
            print(
                f"| {name} | {'bf16' if bf16 else 'fp32'} | {fmt(time_act(cfg, args.act_repeats))} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
