"""`make demo`: the main job on an embedded default. (Filled in as the pieces land; for now: env check.)"""

from __future__ import annotations

from cqnas_lerobot.envs import MetaWorldEnv, select_gl_backend


def main() -> None:
    backend = select_gl_backend()
    env = MetaWorldEnv("drawer-open-v3")
    env.reset(seed=0)
    for step in range(1, 201):
        _, _, terminated, _, info = env.step(env.expert_action())
        if terminated:
            break
    print(f"MUJOCO_GL={backend}: drawer-open-v3 expert success={info['is_success']} in {step} steps")


if __name__ == "__main__":
    main()
