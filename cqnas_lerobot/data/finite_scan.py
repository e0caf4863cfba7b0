"""NaN / inf in a LeRobot v3 dataset's numeric columns, found by reading the columns themselves.

The stats in meta/ can miss them (a data file edited or repaired after the stats were computed, stats
computed with NaN-skipping reductions), and lerobot-train then meets the value only when a batch happens to
sample it, mid-run. Reading the few columns training uses from data/*/*.parquet takes well under a second
for datasets of this size, so it is done before the first step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _values(column, n: int) -> np.ndarray:
    col = column.combine_chunks()
    while str(col.type).startswith(("fixed_size_list", "list", "large_list")):
        col = col.flatten()
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(n, -1)


def nonfinite_episodes(root: Path | str, keys: list[str]) -> dict[str, list[int]]:
    """{key: sorted episode indices whose `key` holds NaN / inf} over the dataset's data files; keys without
    a problem (or without a column) are absent. No data files (a dataset not on disk): {}."""
    import pyarrow.parquet as pq

    bad: dict[str, set[int]] = {}
    for path in sorted((Path(root) / "data").glob("*/*.parquet")):
        names = set(pq.read_schema(path).names)
        columns = [k for k in keys if k in names]
        if not columns or "episode_index" not in names:
            continue
        table = pq.read_table(path, columns=["episode_index", *columns])
        episodes = np.asarray(table.column("episode_index").to_numpy(), dtype=np.int64)
        for key in columns:
            try:
                values = _values(table.column(key), table.num_rows)
            except (TypeError, ValueError):  # not a numeric column: nothing to scan
                continue
            rows = ~np.isfinite(values).all(axis=1)
            if rows.any():
                bad.setdefault(key, set()).update(episodes[rows].tolist())
    return {key: sorted(eps) for key, eps in bad.items()}
