"""What an experiment is made of: observation settings, methods, runs, and the shared constants."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CACHE = ROOT / "outputs" / "experiments" / "datasets"
DEFAULT_TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
EVAL_SEED = 100_000  # cqnas-train's held-out evaluation seeds (episode i: EVAL_SEED + i); ACT uses the same
# Execution modes are also evaluated on these start states (episode i: VALIDATION_SEED + i, as many episodes),
# where the best mode is chosen, so that the mode reported on EVAL_SEED's episodes is chosen out of sample.
VALIDATION_SEED = EVAL_SEED + 50_000
# The CPU-sized CQN-AS state config on top of policies/demo_state.json (K=4, frame stack 1).
CPU_STATE = {"policy.hidden_dim": 128, "batch_size": 64}
CPU_PIXELS: dict = {}  # policies/drawer_open_pixels.json is CPU-sized already (hidden 128, batch 64)
KEEP_CHECKPOINTS = False  # a finished run's checkpoints/ (weights + online replay) are deleted; policy/ stays


@dataclass(frozen=True)
class Observation:
    """How one observation setting is generated, trained and evaluated."""

    name: str
    datagen_config: str  # cqnas-datagen preset (its noise is overridden by --noise)
    datagen_args: dict
    train_config: str  # cqnas-train config
    train_args: dict  # CPU-size overrides for cqnas-train
    env_args: dict  # --env.* for lerobot-eval (cqnas-train's come from train_config)
    eval_env_type: str = "cqnas_metaworld"  # lerobot-eval --env.type for ACT: where cqnas-train evaluates


OBSERVATIONS = {
    "state": Observation(
        "state", "datasets_cfg/metaworld_state_noisy.yaml", {}, "policies/demo_state.json", CPU_STATE,
        {"obs_type": "state", "state_type": "full"},
    ),
    "pixels": Observation(  # 84x84 corner2 camera + 4-dim hand state, frame stack 2
        "pixels", "datasets_cfg/metaworld_noisy.yaml", {"state_type": "hand"},
        "policies/drawer_open_pixels.json", CPU_PIXELS,
        {"obs_type": "pixels_agent_pos", "state_type": "hand", "cameras": "[corner2]", "image_size": 84},
    ),
    "aloha_pixels": Observation(  # gym-aloha: 84x84 top camera (one cheap render per step) + 14-dim joints
        "aloha_pixels", "datasets_cfg/aloha_transfer_cube_noisy.yaml", {}, "policies/transfer_cube_pixels.json",
        {}, {"obs_type": "pixels_agent_pos", "camera": "top", "image_size": 84}, eval_env_type="cqnas_aloha",
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Method:
    """A trained agent: `kind` cqnas (cqnas-train + `overrides`), act (lerobot-train --policy.type=act) or
    act_prior (the cell's ACT, then cqnas-train + `overrides` with that ACT as the BC prior)."""

    name: str  # folder-safe id
    label: str
    kind: str = "cqnas"
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    """One (setting, method, task, seed) cell; `setting` is what the experiment varies besides the method."""

    setting: str
    method: Method
    task: str
    seed: int
    obs: str = "state"
    noise: str = "noisy"


def run_paths(out: Path, run: Run) -> tuple[Path, Path]:
    """(result JSON, run folder) of a run under an experiment's --out (or --records)."""
    base = Path(out) / "runs" / run.setting / run.method.name / run.task
    return base / f"seed{run.seed}.json", base / f"seed{run.seed}"
