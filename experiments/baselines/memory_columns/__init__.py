"""lerobot-train plugin: LeRobot's dataset reader answers its delta-timestamp queries from columns in memory.

    PYTHONPATH=. lerobot-train --dataset.discover_packages_path=experiments.baselines.memory_columns ...

Why: LeRobot 0.6.1 reads each sample's action chunk through datasets' Arrow formatting, which builds one
`torch.tensor` per number and deep-copies the features on every query (huggingface/lerobot#2895). Measured
on the campaign's 1.6k-frame state dataset, one CPU thread, ACT at batch 256 and chunk 16: 2.3 s of data
against 1.1 s of update per step. Here each numeric column is stacked into one tensor the first time it is
queried and indexed after that, so the items are the same, bit for bit
(tests/data/test_memory_columns.py). Image and video columns are left to LeRobot: decoding a
whole image column into memory is not what a big dataset wants.
"""

from __future__ import annotations

import sys

import torch
from lerobot.datasets.dataset_reader import DatasetReader

STOCK_QUERY = DatasetReader._query_hf_dataset  # LeRobot's own, kept for the columns not held here


def query_from_memory(self: DatasetReader, query_indices: dict[str, list[int]]) -> dict:
    """DatasetReader._query_hf_dataset, with numeric columns served from tensors held on the reader."""
    held = self.__dict__.setdefault("_memory_columns", {})
    stock_keys, result = {}, {}
    for key, q_idx in query_indices.items():
        if key in self._meta.video_keys:
            continue
        if self._meta.features.get(key, {}).get("dtype") in ("image", "video"):
            stock_keys[key] = q_idx
            continue
        rows = len(self.hf_dataset)
        if key not in held or held[key].shape[0] != rows:  # a reloaded dataset gets a fresh column
            held[key] = torch.stack(list(self.hf_dataset[key]))
        relative = (
            q_idx
            if self._absolute_to_relative_idx is None
            else [self._absolute_to_relative_idx[i] for i in q_idx]
        )
        result[key] = held[key][relative]
    if stock_keys:
        result.update(STOCK_QUERY(self, stock_keys))
    return result


DatasetReader._query_hf_dataset = query_from_memory
print(f"{__name__}: LeRobot's dataset reader answers numeric queries from memory", file=sys.stderr)
