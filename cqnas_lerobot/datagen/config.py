"""What `cqnas-datagen` generates: one config for both suites, checked before any work is done."""

from __future__ import annotations

from dataclasses import dataclass, field

from cqnas_lerobot.batch_layout import OBS_IMAGE, OBS_IMAGES_PREFIX
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.datagen.noise import NoiseConfig, get_preset

SUITES = ("metaworld", "aloha")


@dataclass
class GenerateConfig:
    """What to generate. `dataset` names the output (repo_id, root: new, or one this command left unfinished) and is the same
    section the loader reads, so one preset file serves `cqnas-datagen` and `DatasetConfig.from_file`.

    Args:
        suite: "metaworld", or "aloha" (gym-aloha transfer_cube: scripted bimanual expert replayed in joint
            space, LeRobot's aloha layout; see cqnas_lerobot/datagen/aloha.py).
        task: Meta-World v3 task ('drawer-open', 'push-v3', 'metaworld-pick-place-v3'). Most likely changed.
        num_episodes: Episodes to write (with keep_failed=false: successful episodes to write).
        seed: Episode e resets the env with seed + e and seeds its noise with (seed, e).
        noise: Preset name: clean | noisy | very_noisy. Most likely changed.
        noise_scale: Multiplier on every noise magnitude and probability (noise sweeps).
        skill_range: Override the preset's per-episode operator skill range [low, high].
        obs_type: "pixels_agent_pos" (state + cameras) or "state".
        state_type: "full" (39-dim Meta-World observation) or "hand" (4-dim, LeRobot's agent_pos).
        cameras: Meta-World camera names; each becomes observation.images.<camera>.
        image_size: Rendered size (square).
        lerobot_format: Match LeRobot's `--env.type=metaworld`: one camera stored as observation.image, the
            4-dim hand state, rendered with LeRobot's settings (shadows on; slow at 480).
        use_videos: Store cameras as video (LeRobot's default codec); false: PNG images in parquet.
        max_episode_steps: Step limit (truncation).
        keep_failed: Keep episodes that end without success.
        max_attempts: With keep_failed=false, give up after this many episodes (default 5 x num_episodes).
        robot_type: Stored in info.json.
        summary_path: Optional JSON file for the per-episode success / length / jerk summary.
    """

    suite: str = "metaworld"
    task: str = "drawer-open-v3"
    num_episodes: int = 20
    seed: int = 0
    noise: str = "noisy"
    noise_scale: float = 1.0
    skill_range: list[float] | None = None
    obs_type: str = "pixels_agent_pos"
    state_type: str = "full"
    cameras: list[str] = field(default_factory=lambda: ["corner2"])
    image_size: int = 84
    lerobot_format: bool = False
    use_videos: bool = True
    max_episode_steps: int = 200
    keep_failed: bool = True
    max_attempts: int | None = None
    robot_type: str = "sawyer"
    summary_path: str | None = None
    dataset: DatasetConfig = field(default_factory=DatasetConfig)

    def __post_init__(self):
        for name, low in (("num_episodes", 1), ("seed", 0), ("image_size", 1), ("max_episode_steps", 1)):
            if getattr(self, name) < low:
                raise ValueError(f"{name}={getattr(self, name)} must be >= {low}")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise ValueError(f"max_attempts={self.max_attempts} must be >= 1 (or null: 5 x num_episodes)")
        if self.noise_scale < 0:
            raise ValueError(f"noise_scale={self.noise_scale} must be >= 0 (0: clean)")
        if self.suite not in SUITES:
            raise ValueError(f"--suite='{self.suite}': use 'metaworld' or 'aloha'")
        if self.suite == "aloha":
            self._check_aloha()
            return
        if self.obs_type not in ("pixels_agent_pos", "state"):
            raise ValueError(f"obs_type='{self.obs_type}': use 'pixels_agent_pos' or 'state'")
        if self.lerobot_format:
            if self.obs_type != "pixels_agent_pos" or len(self.cameras) != 1:
                raise ValueError(
                    "lerobot_format=true needs obs_type='pixels_agent_pos' and exactly one camera"
                )
            self.state_type = "hand"
        if self.obs_type == "pixels_agent_pos" and not self.cameras:
            raise ValueError(
                "obs_type='pixels_agent_pos' needs at least one camera (or use obs_type='state')"
            )

    def _check_aloha(self) -> None:
        """Settings that have no meaning for the aloha suite."""
        from cqnas_lerobot.envs.aloha_env import TASK_ALIASES  # gym-aloha: loaded for this suite only

        if self.task not in TASK_ALIASES:
            raise ValueError(f"--task='{self.task}' is not a gym-aloha task: use transfer_cube or insertion")
        if len(self.cameras) != 1:
            raise ValueError(
                f"--cameras={self.cameras}: the aloha suite renders exactly one camera (e.g. [top])"
            )
        if self.obs_type != "pixels_agent_pos" or self.lerobot_format:
            raise ValueError(
                "the aloha suite writes LeRobot's aloha layout: use obs_type=pixels_agent_pos, lerobot_format=false"
            )

    @property
    def pixels(self) -> bool:
        return self.obs_type == "pixels_agent_pos"

    @property
    def attempt_limit(self) -> int:
        """Episodes to try at most: every one is kept with keep_failed, else up to 5 tries per kept one."""
        return self.max_attempts or (self.num_episodes if self.keep_failed else 5 * self.num_episodes)

    def image_key(self, camera: str) -> str:
        return OBS_IMAGE if self.lerobot_format else OBS_IMAGES_PREFIX + camera

    def noise_config(self) -> NoiseConfig:
        """The noise preset, scaled, with the skill range override."""
        noise = get_preset(self.noise, self.noise_scale)
        if self.skill_range is not None:
            noise.skill_range = list(self.skill_range)
            noise.__post_init__()
        return noise
