"""The cqnas-train config: every knob of the offline-to-online run in one draccus dataclass.

cqnas-train --config_path=policies/drawer_open_state.json --dataset.root=... --online_steps=5000
cqnas-train --policy.path=<hub id or folder> ...      # start from an existing policy
cqnas-train --config_path=<run>/train_config.json --resume=true
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs import parser
from lerobot.configs.policies import PreTrainedConfig

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.sampler import SAMPLINGS
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.envs.lerobot_envs import AnyEnvConfig
from cqnas_lerobot.run_lock import LOCK_NAME
from cqnas_lerobot.train.resume import check_resume

TRAIN_CONFIG_NAME = "train_config.json"

# The numeric flags that count or divide, with their least value: checked before any folder is written (a
# --log_freq=0 would otherwise divide by zero after the first update, inside a half-made run folder).
MIN_VALUES = {
    "seed": 0, "offline_steps": 0, "online_steps": 0, "batch_size": 1, "n_envs": 1, "warmup_steps": 0,
    "bc_only_steps": 0, "eval_freq": 0, "eval_episodes": 0, "eval_n_envs": 1, "eval_seed": 0,
    "max_episode_steps": 0, "video_episodes": 0, "save_freq": 0, "keep_checkpoints": 0, "log_freq": 1, "num_threads": 0,
}  # fmt: skip
MIN_HINTS = {
    "log_freq": " (log the losses every N updates; 1 logs every update)",
    "seed": " (numpy and gymnasium take non-negative seeds)",
    "eval_seed": " (numpy and gymnasium take non-negative seeds)",
}


def check_policy_type(policy_path: str) -> None:
    """`--policy.path` must hold a CQN-AS policy; said before its `--policy.*` overrides are parsed, which for
    another type end in argparse's "unrecognized arguments"."""
    policy_type = PreTrainedConfig.from_pretrained(policy_path).type
    if policy_type != "cqnas":
        raise ValueError(
            f"--policy.path={policy_path} holds a '{policy_type}' policy: cqnas-train trains only "
            f"--policy.type=cqnas (its --policy.* options do not apply); point --policy.path at a CQN-AS "
            f"policy folder, or start anew with --policy.type=cqnas"
        )


@dataclass
class CQNASTrainConfig:
    """Args:
    dataset: the demonstrations (a LeRobot v3 dataset: repo id and/or local root, key mapping).
    env: the env used online and for evaluation: any LeRobot env type (`--env.type=cqnas_metaworld`, the
        default, or LeRobot's `metaworld`, `aloha`, ..., or a `lerobot_env_*` plugin's), built and processed
        as lerobot-eval builds it. Its keys and shapes must match the dataset's (checked before training).
    policy: `--policy.type=cqnas` (+ dotted overrides) or `--policy.path=<folder or hub id>`.
    output_dir: run folder (checkpoints/, policy/, logs, plots); must not exist unless resuming.
    resume: continue the run in `output_dir` from its newest checkpoint that loads completely (a damaged newer
        one is named and moved to `damaged_checkpoints/`; refused when there is none). A finished
        run resumed with a larger `online_steps` (or, before any online step, `offline_steps`) trains on to
        the new budget; a budget below what the checkpoint already ran is refused.
    allow_fresh_start: with `resume`, start from scratch in `output_dir` when it holds no checkpoint that
        loads completely (a job relaunched by a scheduler) instead of refusing; nothing is deleted: what an
        earlier run left there is moved to `<output_dir>/before_fresh_start_<time>/`.
    trust_checkpoint: Ignored (kept so that train_config.json files that hold it still load): checkpoints
        from before manifests (a pickle, `training_state.pt`) are refused, never read.
    seed: seeds torch, numpy and the online envs; evaluation uses seeds from `eval_seed` on (held out).
    offline_steps: gradient updates on the demonstrations only (BC + Q pretraining).
    online_steps: environment steps of online fine-tuning (summed over the parallel envs).
    batch_size: samples from ALL data per update; as many again come from the demo/success buffer
        (the paper's 256 + 256). Per process under `accelerate launch` / torchrun (offline phase).
    utd_ratio: gradient updates per environment step online (the paper: 1; its state recipe: 0.5).
    replay_sampling: "episodes" (the authors': an episode uniformly, then a frame in it) or "frames"
        (uniform over frames: long, usually failed, episodes weigh more).
    n_envs / async_envs: parallel online envs (gymnasium AsyncVectorEnv when async and n_envs > 1).
    warmup_steps: uniformly random online actions before the policy acts (0: the paper with demos).
    bc_only_steps: with a BC prior, the first online env steps (and the evaluations among them) execute the
        BC policy's chunk: the critic trains on them but may override the BC policy only afterwards (0: from
        the start). A warm-up against the dip of a critic that overrides before it has seen online data.
    eval_freq: evaluate every this many updates offline / env steps online (0: only at phase ends).
    eval_episodes: episodes per evaluation; eval_n_envs: envs stepping them at once, one batched forward
        per step (an env whose episode ends takes the next one; 3-5 about halve a 20-episode evaluation).
        eval_episodes 0 (with --online_steps=0): an offline-only run that needs no env at all (no evaluation,
        no env check), for a dataset whose environment cqnas-train cannot run; evaluate the export elsewhere
        (lerobot-eval).
    max_episode_steps: end online and evaluation episodes after this many steps (0: the env's own limit,
        the one lerobot-eval runs to; LeRobot's metaworld env runs 500).
    video_episodes: evaluation episodes written to an mp4 at each phase end (0: none).
    save_freq: checkpoint every this many updates offline / env steps online (0: only at phase ends).
    keep_checkpoints: newest checkpoints kept in <run>/checkpoints (each holds the online replay buffer);
        older ones are deleted after a new one is complete (0: keep all).
    log_freq: log losses every this many updates.
    tensorboard: also write tensorboard event files (needs the tensorboard package).
    wandb / wandb_project: also log to Weights & Biases in offline mode (needs wandb).
    num_threads: torch CPU threads (0: torch's default).
    """

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    env: AnyEnvConfig = field(default_factory=CQNASMetaWorldEnvConfig)
    policy: PreTrainedConfig | None = None
    output_dir: Path | None = None
    job_name: str = "cqnas"
    resume: bool = False
    allow_fresh_start: bool = False
    trust_checkpoint: bool = False
    seed: int = 1000
    offline_steps: int = 2000
    online_steps: int = 2000
    batch_size: int = 256
    utd_ratio: float = 1.0
    replay_sampling: str = "episodes"
    n_envs: int = 1
    async_envs: bool = False
    warmup_steps: int = 0
    bc_only_steps: int = 0
    eval_freq: int = 0
    eval_episodes: int = 10
    eval_n_envs: int = 1
    eval_seed: int = 100_000
    max_episode_steps: int = 0
    video_episodes: int = 2
    save_freq: int = 0
    keep_checkpoints: int = 2
    log_freq: int = 50
    tensorboard: bool = False
    wandb: bool = False
    wandb_project: str = "cqnas_lerobot"
    num_threads: int = 0

    def __post_init__(self):
        policy_path = parser.get_path_arg("policy")
        if policy_path:
            overrides = parser.get_cli_overrides("policy") or []
            if overrides:  # parsed against the folder's own type: another type's parser rejects CQN-AS flags
                check_policy_type(policy_path)
            self.policy = PreTrainedConfig.from_pretrained(policy_path, cli_overrides=overrides)
            self.policy.pretrained_path = Path(policy_path)

    @property
    def uses_env(self) -> bool:
        """False for an offline-only run without evaluation (--online_steps=0 --eval_episodes=0)."""
        return self.online_steps > 0 or self.eval_episodes > 0

    def validate(self) -> None:
        """Every check before work: the values, then the run folder (cli.prepare locks it in between)."""
        self.validate_values()
        self.validate_output_dir()

    def validate_values(self) -> None:
        """The flags alone, before anything is written: each refusal is one line naming the flag."""
        if self.policy is None:
            raise ValueError("no policy: pass --policy.type=cqnas or --policy.path=<folder or hub id>")
        if self.policy.type != "cqnas":
            source = (
                f"--policy.path={self.policy.pretrained_path} holds a '{self.policy.type}' policy"
                if self.policy.pretrained_path
                else f"--policy.type={self.policy.type}"
            )
            raise ValueError(f"{source}: cqnas-train trains only --policy.type=cqnas")
        for name, low in MIN_VALUES.items():
            value = getattr(self, name)
            if value < low:
                raise ValueError(f"--{name}={value} must be >= {low}{MIN_HINTS.get(name, '')}")
        if not (self.utd_ratio > 0 and math.isfinite(self.utd_ratio)):
            raise ValueError(f"--utd_ratio={self.utd_ratio} must be a number > 0 (e.g. 1 or 0.5)")
        if self.eval_episodes == 0 and self.online_steps > 0:
            raise ValueError(
                f"--eval_episodes=0 (no env) but --online_steps={self.online_steps}: online fine-tuning needs "
                f"the env; pass --online_steps=0 for an offline-only run, or --eval_episodes >= 1"
            )
        if self.replay_sampling not in SAMPLINGS:
            raise ValueError(f"--replay_sampling={self.replay_sampling}: use one of {SAMPLINGS}")
        if self.policy.push_to_hub and not self.policy.repo_id:
            raise ValueError(
                "--policy.push_to_hub=true needs --policy.repo_id=<user/name> (or push_to_hub=false)"
            )
        if self.output_dir is None:
            stamp = dt.datetime.now().strftime("%Y-%m-%d/%H-%M-%S")
            self.output_dir = Path("outputs/train") / f"{stamp}_{self.job_name}"
        self.output_dir = Path(self.output_dir)

    def validate_output_dir(self) -> None:
        """A new run needs an empty folder; a resume needs a checkpoint that fits the budgets."""
        written = (
            [p for p in self.output_dir.iterdir() if p.name != LOCK_NAME] if self.output_dir.is_dir() else []
        )
        if not self.resume and written:
            raise FileExistsError(
                f"--output_dir={self.output_dir} already exists: pick a new one, or pass --resume=true"
            )
        if self.resume:
            check_resume(self)  # before any work: a checkpoint exists and the budgets fit it

    @classmethod
    def __get_path_fields__(cls) -> list[str]:
        return ["policy"]


def owed_updates(env_step: int, utd_ratio: float) -> int:
    """Online updates due after `env_step` env steps at `utd_ratio` (1e-9: 0.1 x 30 is 3, not 2.999...)."""
    return int(env_step * utd_ratio + 1e-9)


def planned_updates(offline_steps: int, online_steps: int, utd_ratio: float) -> int:
    """The gradient updates a run of this budget makes: every offline step, then `utd_ratio` per env step
    (the online loop's count; experiments/ size other methods' budgets by it)."""
    return offline_steps + owed_updates(online_steps, utd_ratio)
