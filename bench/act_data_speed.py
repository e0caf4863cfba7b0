"""What the ACT baseline's dataset plugin (experiments/baselines/memory_columns) saves: seconds to read one
lerobot-train batch (ACT's delta_timestamps: an action chunk per sample) from a LeRobot dataset with
LeRobot's own reader, against the same reader with the plugin, in the same run. Each row's reads are
repeated `--repeats` times, interleaved, and the fastest is kept; the last column checks the items are equal.

    .venv/bin/python bench/act_data_speed.py [--root outputs/experiments/datasets/state_push-v3_noisy_20ep]
        [--batch 128] [--chunks 16 100]

Without --root it writes a 20-episode noisy push-v3 state dataset with cqnas-datagen (about a minute).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import experiments.baselines.memory_columns as plugin
from experiments.common import ROOT, launch


def read_batch(root: Path, chunk: int, indices: list[int], query) -> tuple[float, list[dict]]:
    DatasetReader._query_hf_dataset = query
    fps = json.loads((root / "meta/info.json").read_text())["fps"]
    ds = LeRobotDataset(
        "local/bench", root=root, delta_timestamps={"action": [i / fps for i in range(chunk)]}
    )
    ds[0]  # the plugin stacks its columns on the first query: a one-off, not a per-batch cost
    t0 = time.perf_counter()
    items = [ds[i] for i in indices]
    return time.perf_counter() - t0, items


def same(a: list[dict], b: list[dict]) -> bool:
    return all(
        torch.equal(x[k], y[k]) if torch.is_tensor(x[k]) else x[k] == y[k] for x, y in zip(a, b) for k in x
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, help="a LeRobot dataset folder; default: generate one")
    p.add_argument("--batch", type=int, default=128, help="samples per batch (the campaign's ACT: 2 x 64)")
    p.add_argument(
        "--chunks", type=int, nargs="+", default=[16, 100], help="ACT chunk sizes (ours 16, ACT's 100)"
    )
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root
        if root is None:
            root = Path(tmp) / "data"
            launch.run_tool(
                "cqnas-datagen",
                [f"--config_path={ROOT / 'datasets_cfg/metaworld_state_noisy.yaml'}", "--task=push-v3",
                 "--num_episodes=20", f"--dataset.root={root}", "--dataset.repo_id=local/bench"],
                Path(tmp) / "datagen.log", inprocess=True,
            )  # fmt: skip
        frames = json.loads((root / "meta/info.json").read_text())["total_frames"]
        indices = torch.randint(frames, (args.batch,), generator=torch.Generator().manual_seed(0)).tolist()
        print(f"{root}: {frames} frames, batch {args.batch}, one thread, fastest of {args.repeats}\n")
        print("| chunk | LeRobot's reader s/batch | with the plugin s/batch | speed-up | items equal |")
        print("|---|---|---|---|---|")
        for chunk in args.chunks:
            best = {"stock": float("inf"), "memory": float("inf")}
            for _ in range(args.repeats):
                t_stock, stock = read_batch(root, chunk, indices, plugin.STOCK_QUERY)
                t_mem, held = read_batch(root, chunk, indices, plugin.query_from_memory)
                best = {"stock": min(best["stock"], t_stock), "memory": min(best["memory"], t_mem)}
            ratio = best["stock"] / best["memory"]
            print(
                f"| {chunk} | {best['stock']:.3f} | {best['memory']:.3f} | {ratio:.1f}x | {same(stock, held)} |"
            )


if __name__ == "__main__":
    main()
