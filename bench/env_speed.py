"""Environment throughput on this machine: sim steps/s without rendering, and with one 84x84 camera
with and without the cheap-render settings (shadows, reflections, multisampling off).

    .venv/bin/python bench/env_speed.py [--steps 300] [--tasks drawer-open-v3 push-v3 pick-place-v3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cqnas_lerobot.envs import MetaWorldEnv, select_gl_backend

MODES = {  # name -> MetaWorldEnv kwargs
    "state (no render)": dict(obs_type="state"),
    "84x84 camera, default render": dict(obs_type="pixels_agent_pos", fast_render=False),
    "84x84 camera, cheap render": dict(obs_type="pixels_agent_pos", fast_render=True),
}


def steps_per_second(task: str, steps: int, **kwargs) -> float:
    env = MetaWorldEnv(task, max_episode_steps=500, **kwargs)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(np.zeros(4))  # first render creates the GL context: keep it out of the timing
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 4))
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main():
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--tasks", nargs="+", default=["drawer-open-v3", "push-v3", "pick-place-v3"])
    args = parser.parse_args()

    print(f"MUJOCO_GL={select_gl_backend()}, {args.steps} random-action steps per cell\n")
    print(f"| task | {' | '.join(MODES)} | cheap/default |")
    print(f"|---|{'---:|' * (len(MODES) + 1)}")
    for task in args.tasks:
        rates = {mode: steps_per_second(task, args.steps, **kw) for mode, kw in MODES.items()}
        cells = " | ".join(f"{rate:,.0f}" for rate in rates.values())
        ratio = rates["84x84 camera, cheap render"] / rates["84x84 camera, default render"]
        print(f"| {task} | {cells} | {ratio:.1f}x |")


if __name__ == "__main__":
    main()
