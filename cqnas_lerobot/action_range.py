"""The dataset's action range against the actions the env executes.

A dataset recorded in other units (joint targets in [-3, 3], say) trains without complaint, and the policy
then acts in that range; an env whose box is [-1, 1] (Meta-World) clips everything beyond it, so the critic
learns values of actions the env never executes. cqnas-train compares the dataset's action stats (min / max
per dimension, meta/stats.json) with the env's action space before training and refuses a range outside it;
`--dataset.rescale_actions=[low,high]` maps the dataset's range onto the box instead (the loader applies
`rescale_map` to the actions and their stats). lerobot-train has no env, so it only warns, naming the range.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

# Env types whose declared action box is not what they execute: gym-aloha declares [-1, 1] and runs the
# absolute joint targets its datasets hold, unclipped (as lerobot-eval does); they are not checked.
UNENFORCED_BOX_ENVS = ("aloha",)
# Box used for the warning under lerobot-train: what normalised-action envs (Meta-World, LIBERO) execute.
COMMON_BOX = (-1.0, 1.0)
TOLERANCE = 1e-5  # float32 stats of actions clipped to the box sit on it
# Recorded noise past the limits (cqnas-datagen's noisy aloha grippers reach 1.026 of [0, 1]) is clipped by
# the env a little and only warned about; actions in other units (x3, degrees) leave the box far beyond this.
OVERSHOOT = 0.05  # of the box's width


class ActionRangeError(ValueError):
    """The dataset's actions lie outside what the env executes; the message names both ranges and the fix."""


def stats_range(stats: dict | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(min, max) per dimension from a feature's stats, None when they are missing."""
    if not stats or "min" not in stats or "max" not in stats:
        return None
    lo = np.asarray(stats["min"], np.float64).reshape(-1)
    hi = np.asarray(stats["max"], np.float64).reshape(-1)
    return lo, hi


def _fmt(values) -> str:
    values = np.asarray(values, np.float64).reshape(-1)
    if np.all(values == values[0]):
        return f"{values[0]:.4g}"
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def span(lo, hi) -> str:
    """'[-3, 3]' when every dimension has the same range, else the per-dimension min and max."""
    lo, hi = np.asarray(lo).reshape(-1), np.asarray(hi).reshape(-1)
    if len(np.unique(lo)) == 1 and len(np.unique(hi)) == 1:
        return f"[{_fmt(lo)}, {_fmt(hi)}]"
    return f"min {_fmt(lo)} / max {_fmt(hi)} per dimension"


def outside(lo, hi, low, high, slack: float = 0.0) -> np.ndarray:
    """Dims whose [lo, hi] leaves the box [low, high] by more than `slack` x the box's width (unbounded box
    dims never do)."""
    lo, hi, low, high = (np.asarray(x, np.float64).reshape(-1) for x in (lo, hi, low, high))
    with np.errstate(invalid="ignore"):  # unbounded dims compare as False
        width = np.where(np.isfinite(high - low), high - low, 0.0)
        below = np.isfinite(low) & (
            lo < low - np.maximum(TOLERANCE * np.maximum(1.0, np.abs(low)), slack * width)
        )
        above = np.isfinite(high) & (
            hi > high + np.maximum(TOLERANCE * np.maximum(1.0, np.abs(high)), slack * width)
        )
    return np.flatnonzero(below | above)


def rescale_map(lo, hi, target: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(scale, offset) per dimension taking [lo, hi] onto `target`: a' = scale * a + offset. A constant
    dimension keeps its value, clipped into the target."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    low, high = float(target[0]), float(target[1])
    width = hi - lo
    const = width <= 0
    scale = np.where(const, 0.0, (high - low) / np.where(const, 1.0, width))
    offset = np.where(const, np.clip(lo, low, high), low - scale * lo)
    return scale, offset


def rescale_stats(stats: dict, scale: np.ndarray, offset: np.ndarray) -> dict:
    """A feature's LeRobot stats after a' = scale * a + offset (scale >= 0): location stats (min, max,
    mean, quantiles) move with it, std scales, counts stay."""
    out = {}
    for key, value in stats.items():
        arr = np.asarray(value)
        if key == "count" or arr.dtype.kind not in "fiu" or arr.shape[-1:] != scale.shape:
            out[key] = value
        elif key == "std":
            out[key] = (arr * scale).astype(np.float32)
        else:
            out[key] = (arr * scale + offset).astype(np.float32)
    return out


def check_against_box(lo, hi, space, env_name: str, env_type: str) -> None:
    """Refuse (ActionRangeError, one line) dataset actions outside the env's action box."""
    if env_type in UNENFORCED_BOX_ENVS or not hasattr(space, "low"):
        return
    low = np.broadcast_to(np.asarray(space.low, np.float64), space.shape).reshape(-1)
    high = np.broadcast_to(np.asarray(space.high, np.float64), space.shape).reshape(-1)
    bad = outside(lo, hi, low, high, OVERSHOOT)
    if not len(bad):
        if len(near := outside(lo, hi, low, high)):
            log.warning(
                "the dataset's actions on dims %s span %s, a little beyond the env's box %s (%s): the env clips "
                "them", near.tolist(), span(lo[near], hi[near]), span(low[near], high[near]), env_name,
            )  # fmt: skip
        return
    bounded = np.isfinite(low).all() and np.isfinite(high).all()
    uniform = bounded and len(np.unique(low)) == 1 and len(np.unique(high)) == 1
    fix = (
        f"pass --dataset.rescale_actions=[{low[0]:g},{high[0]:g}] to map the dataset's range onto the env's "
        f"box, or use the env (--env.* options) the dataset was recorded in"
        if uniform
        else "use the env (--env.* options) the dataset was recorded in, or rescale the dataset's actions "
        "into the env's box (--dataset.rescale_actions=[low,high] maps every dimension onto one range)"
    )
    dims = bad.tolist()
    raise ActionRangeError(
        f"action: the dataset's actions span {span(lo[bad], hi[bad])} (dims {dims}) but the env ({env_name}) "
        f"executes {span(low[bad], high[bad])} and clips the rest, so the critic would learn from actions the "
        f"env never runs: {fix}"
    )


def warn_without_env(stats: dict | None, source: str) -> None:
    """lerobot-train: no env to check against; warn when the range leaves the common [-1, 1] box."""
    rng = stats_range(stats)
    if rng is None:
        return
    lo, hi = rng
    if len(outside(lo, hi, np.full_like(lo, COMMON_BOX[0]), np.full_like(hi, COMMON_BOX[1]))):
        log.warning(
            "%s: the dataset's actions span %s, outside [-1, 1]; lerobot-train has no env to check them "
            "against: evaluate in an env that executes this range (Meta-World and LIBERO clip to [-1, 1]; "
            "cqnas-train checks the range against its env, and its --dataset.rescale_actions=[-1,1] maps it there)",
            source, span(lo, hi),
        )  # fmt: skip


def rescale_actions(actions: np.ndarray, stats: dict | None, target) -> tuple[np.ndarray, dict]:
    """`actions` [N, A] mapped from the dataset's range (its stats, else the actions' own) onto `target`
    [low, high], with their stats mapped alike (stats computed from the result when there were none)."""
    rng = stats_range(stats)
    lo, hi = (
        rng if rng is not None and rng[0].shape == actions.shape[1:] else (actions.min(0), actions.max(0))
    )
    scale, offset = rescale_map(lo, hi, target)
    out = (actions * scale + offset).astype(np.float32)
    if stats is None:
        stats = {
            "min": lo,
            "max": hi,
            "mean": actions.mean(0),
            "std": actions.std(0),
            "count": [len(actions)],
        }
    log.info("actions rescaled from %s onto %s (--dataset.rescale_actions)", span(lo, hi), span(*target))
    return out, rescale_stats(stats, scale, offset)
