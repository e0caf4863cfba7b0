"""Samples/s of the in-memory window sampler (cqnas_lerobot.data.sampler.EpisodeBuffer).

    .venv/bin/python bench/sampler_speed.py [--batch 256 --action-sequence 16 --frame-stack 4]

Synthetic episodes (100 x 100 frames) so the number measures the sampler, not a dataset. Prints one row
per (observation, horizon): H = 1 (1-step / n-step backup) and H = K (chunked backup).
Targets: >= 5,000 samples/s state, >= 2,000 samples/s with one 84x84 camera.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from cqnas_lerobot.data.sampler import EpisodeBuffer


def build(kind: str, S: int, K: int, H: int, episodes: int, length: int, rng) -> EpisodeBuffer:
    images = {"observation.images.corner2": (3, 84, 84)} if kind == "pixels" else {}
    buf = EpisodeBuffer(S, K, H, action_dim=4, state_dim=39, image_shapes=images, capacity=episodes * length)
    for e in range(episodes):
        imgs = {k: rng.integers(0, 255, (length, *s), dtype=np.uint8) for k, s in images.items()}
        buf.append_episode(
            rng.uniform(-1, 1, (length, 4)),
            np.zeros(length),
            states=rng.normal(size=(length, 39)),
            images=imgs,
            demo=e % 2 == 0,
        )
    return buf


def measure(buf: EpisodeBuffer, batch: int, rng, seconds: float) -> float:
    buf.sample(batch, rng)  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        buf.sample(batch, rng)
        n += 1
    return n * batch / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--action-sequence", type=int, default=16)
    p.add_argument("--frame-stack", type=int, default=4)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--length", type=int, default=100)
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    S, K = args.frame_stack, args.action_sequence
    print(
        f"batch {args.batch}, frame stack {S}, action sequence {K}, torch threads {torch.get_num_threads()}"
    )
    print("| observation | H | obs slots | samples/s | target |\n|---|---|---|---|---|")
    for kind, target in (("state", 5000), ("pixels", 2000)):
        for H in (1, K):
            buf = build(kind, S, K, H, args.episodes, args.length, rng)
            sps = measure(buf, args.batch, rng, args.seconds)
            name = "state (39)" if kind == "state" else "state + 84x84 camera"
            print(
                f"| {name} | {H} | {S + H} | {sps:,.0f} | {'ok' if sps >= target else 'MISS'} >= {target:,} |"
            )


if __name__ == "__main__":
    main()
