"""What a run writes as it goes: metrics.jsonl (losses, steps/s), eval.jsonl, learning_curve.png, and
optionally tensorboard / wandb (offline mode)."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import torch

# A bare Figure draws with the Agg canvas: no pyplot, so importing this module leaves the user's backend
# (a notebook's inline one) as it was.
from matplotlib.figure import Figure


def private_tmp(path: Path) -> Path:
    """A temporary name beside `path` that no other writer uses (a fixed name let two processes replace
    each other's file: FileNotFoundError), with `path`'s suffix (matplotlib picks the format from it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}.tmp{path.suffix}")


def replace_atomically(path: Path, write) -> None:
    """`write(tmp)`, then rename it over `path`: a reader sees the old file or the new one, never a part."""
    tmp = private_tmp(Path(path))
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_jsonl_atomic(path: Path, rows: list[dict]) -> None:
    replace_atomically(path, lambda tmp: tmp.write_text("".join(json.dumps(r) + "\n" for r in rows)))


def read_jsonl(path: Path) -> list[dict]:
    path = Path(path)
    return (
        [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
    )


class RunLog:
    def __init__(self, run_dir: Path, config_dict: dict, tensorboard: bool, wandb: bool, wandb_project: str):
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.metrics_path = self.dir / "metrics.jsonl"
        self.eval_path = self.dir / "eval.jsonl"
        self._tb = self._wandb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(self.dir / "tensorboard")
        if wandb:
            import wandb as wandb_lib

            self._wandb = wandb_lib.init(
                project=wandb_project, dir=str(self.dir), mode="offline", config=config_dict, resume="allow"
            )

    def metrics(self, row: dict, step: int) -> None:
        with self.metrics_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        self._external(row, step)

    def cut_back(self, update: int, history: list[dict]) -> int:
        """On resume: drop the metrics rows logged after the checkpoint's `update` (they are logged again) and
        rewrite eval.jsonl from the checkpoint's history. Returns the number of metrics rows dropped."""
        rows = read_jsonl(self.metrics_path)
        kept = [r for r in rows if r.get("update", 0) <= update]
        if len(kept) != len(rows):
            write_jsonl_atomic(self.metrics_path, kept)
        if history:
            self.evals(history, update, external=False)
        else:
            self.eval_path.unlink(missing_ok=True)
            (self.dir / "learning_curve.png").unlink(missing_ok=True)
        return len(rows) - len(kept)

    def evals(self, history: list[dict], step: int, external: bool = True) -> None:
        write_jsonl_atomic(self.eval_path, history)
        last = history[-1]
        if external:
            self._external({f"eval/{k}": v for k, v in last.items() if isinstance(v, int | float)}, step)
        plot_learning_curve(history, self.dir / "learning_curve.png")

    def _external(self, row: dict, step: int) -> None:
        scalars = {k: v for k, v in row.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        if self._tb is not None:
            for k, v in scalars.items():
                self._tb.add_scalar(k, v, step)
        if self._wandb is not None:
            self._wandb.log(scalars, step=step)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.finish()


def plot_learning_curve(history: list[dict], path: Path) -> None:
    """Success rate against training progress: offline updates, then online environment steps."""
    offline = [h for h in history if h["phase"] == "offline"]
    online = [h for h in history if h["phase"] == "online"]
    n_off = max([h["update"] for h in offline], default=0)
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    if offline:
        ax.plot(
            [h["update"] for h in offline],
            [h["success_rate"] for h in offline],
            "o-",
            label="offline (updates)",
        )
    if online:
        xs = [n_off + h["env_step"] for h in online]
        ax.plot(xs, [h["success_rate"] for h in online], "o-", label="online (env steps)")
    # The offline phase shaded and its end marked: left of the line x counts updates, right of it env steps.
    if n_off:
        ax.axvspan(0, n_off, color="grey", alpha=0.12, lw=0, label="offline phase")
    ax.axvline(n_off, color="grey", ls="--", lw=1, label=f"offline phase ends ({n_off} updates)")
    ax.set_xlabel("offline updates, then online environment steps")
    ax.set_ylabel("evaluation success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("cqnas-train learning curve")
    fig.tight_layout()
    replace_atomically(Path(path), lambda tmp: fig.savefig(tmp, dpi=100))


def host_metrics(info: dict) -> dict:
    """An update's metrics with its device tensors as Python floats, in one host sync (float32 -> float64 is
    exact, so the values are .item()'s)."""
    keys = [k for k, v in info.items() if isinstance(v, torch.Tensor)]
    if not keys:
        return info
    values = torch.stack([info[k].double() for k in keys]).tolist()
    return {**info, **dict(zip(keys, values, strict=True))}
