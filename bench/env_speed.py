"""Environment throughput on this machine: sim steps/s without rendering, and with one 84x84 camera
with and without the cheap-render settings (shadows, reflections, multisampling off); then gym-aloha
transfer-cube as shipped (three 640x480 cameras rendered inside every step) against AlohaEnv.

    .venv/bin/python bench/env_speed.py [--steps 300] [--tasks drawer-open-v3 push-v3 pick-place-v3] \
        [--aloha_steps 100]   # 0 skips the gym-aloha table
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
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


ALOHA_MODES = {  # name -> AlohaEnv kwargs (None: gym-aloha's own env as LeRobot's --env.type=aloha makes it)
    "gym-aloha as shipped (obs 480x640)": None,
    "AlohaEnv 84x84, default render": dict(image_size=84, fast_render=False),
    "AlohaEnv 84x84, cheap render": dict(image_size=84, fast_render=True),
    "AlohaEnv 480x640, cheap render": dict(image_size=(480, 640), fast_render=True),
}


def aloha_steps_per_second(steps: int, kwargs: dict | None) -> float:
    if kwargs is None:
        import gym_aloha  # noqa: F401  (registers gym_aloha/*)

        env = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos").unwrapped
        steps = max(5, steps // 10)  # ~2 steps/s: keep the cell short
    else:
        from cqnas_lerobot.envs.aloha_env import AlohaEnv

        env = AlohaEnv("transfer_cube", max_episode_steps=10**6, **kwargs)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    start_pose = np.asarray(obs["agent_pos"], np.float64)
    env.step(start_pose)  # first render creates the GL context: keep it out of the timing
    start = time.perf_counter()
    for _ in range(steps):  # small random joint moves around the start pose
        env.step(start_pose + rng.uniform(-0.05, 0.05, 14))
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main():
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--tasks", nargs="+", default=["drawer-open-v3", "push-v3", "pick-place-v3"])
    parser.add_argument("--aloha_steps", type=int, default=100)
    args = parser.parse_args()

    print(f"MUJOCO_GL={select_gl_backend()}, {args.steps} random-action steps per cell\n")
    print(f"| task | {' | '.join(MODES)} | cheap/default |")
    print(f"|---|{'---:|' * (len(MODES) + 1)}")
    for task in args.tasks:
        rates = {mode: steps_per_second(task, args.steps, **kw) for mode, kw in MODES.items()}
        cells = " | ".join(f"{rate:,.0f}" for rate in rates.values())
        ratio = rates["84x84 camera, cheap render"] / rates["84x84 camera, default render"]
        print(f"| {task} | {cells} | {ratio:.1f}x |")
    if args.aloha_steps > 0:
        rates = {mode: aloha_steps_per_second(args.aloha_steps, kw) for mode, kw in ALOHA_MODES.items()}
        print(f"\n| gym-aloha transfer_cube | {' | '.join(ALOHA_MODES)} |")
        print(f"|---|{'---:|' * len(ALOHA_MODES)}")
        print(f"| steps/s | {' | '.join(f'{r:,.1f}' for r in rates.values())} |")


if __name__ == "__main__":
    main()
