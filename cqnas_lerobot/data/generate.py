"""`cqnas-datagen`: roll out Meta-World's scripted expert through a human-like noise model and write a
LeRobot v3 dataset with LeRobot's own writer.

    cqnas-datagen --config_path=datasets_cfg/metaworld_noisy.yaml \
        --task=push-v3 --dataset.repo_id=local/push_noisy --dataset.root=outputs/datasets/push_noisy

Each frame t holds observation.state / observation.images.<camera> (or observation.image with
`lerobot_format`), the executed action a_t, next.reward (the env's sparse success reward after a_t),
next.done and next.success. Failed episodes are kept (next.success marks them) unless keep_failed=false.
Ctrl-C / SIGTERM: the current episode is discarded, the finished ones are finalised into a valid dataset.
Killed (kill -9, power loss): the complete episodes stay readable; rerunning with the same arguments continues
from the next episode (see partial.py), and so does a rerun with a larger num_episodes on a finished one.
`--suite=aloha` generates gym-aloha transfer-cube instead (cqnas_lerobot/data/aloha_generate.py,
preset datasets_cfg/aloha_transfer_cube_noisy.yaml).
"""

from __future__ import annotations

import json
import logging
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus
import numpy as np

from cqnas_lerobot.batch_layout import ACTION, DONE, OBS_IMAGE, OBS_IMAGES_PREFIX, OBS_STATE, REWARD, SUCCESS
from cqnas_lerobot.cli_errors import SETUP_ERRORS, UserError, report, run_reporting
from cqnas_lerobot.data import partial
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.noise import HumanNoise, action_jerk, get_preset
from cqnas_lerobot.run_lock import FolderLock

logger = logging.getLogger(__name__)


@dataclass
class GenerateConfig:
    """What to generate. `dataset` names the output (repo_id, root: new, or one this command left unfinished) and is the same
    section the loader reads, so one preset file serves `cqnas-datagen` and `DatasetConfig.from_file`.

    Args:
        suite: "metaworld", or "aloha" (gym-aloha transfer_cube: scripted bimanual expert replayed in joint
            space, LeRobot's aloha layout; see cqnas_lerobot/data/aloha_generate.py).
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
        if self.suite not in ("metaworld", "aloha"):
            raise ValueError(f"--suite='{self.suite}': use 'metaworld' or 'aloha'")
        if self.suite == "aloha":
            from cqnas_lerobot.data.aloha_generate import check_aloha_config

            check_aloha_config(self)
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

    @property
    def pixels(self) -> bool:
        return self.obs_type == "pixels_agent_pos"

    def image_key(self, camera: str) -> str:
        return OBS_IMAGE if self.lerobot_format else OBS_IMAGES_PREFIX + camera


def dataset_features(cfg: GenerateConfig, state_dim: int) -> dict:
    vis = "video" if cfg.use_videos else "image"
    state_names = ["x", "y", "z", "gripper"] if state_dim == 4 else None
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (state_dim,), "names": state_names},
        ACTION: {"dtype": "float32", "shape": (4,), "names": ["dx", "dy", "dz", "grip"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": None},
    }
    if cfg.pixels:
        for cam in cfg.cameras:
            features[cfg.image_key(cam)] = {
                "dtype": vis,
                "shape": (cfg.image_size, cfg.image_size, 3),
                "names": ["height", "width", "channels"],
            }
    return features


class _StopFlag:
    """SIGINT/SIGTERM set a flag; the rollout loop checks it between steps."""

    def __init__(self):
        self.signum: int | None = None
        self._previous = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, _frame):
        if self.signum is not None:  # second signal: the user insists
            raise KeyboardInterrupt
        self.signum = signum
        print(
            f"\n{signal.Signals(signum).name}: finishing up (the current episode is discarded) ...",
            file=sys.stderr,
        )

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


def output_root(cfg: GenerateConfig) -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(cfg.dataset.root) if cfg.dataset.root else HF_LEROBOT_HOME / cfg.dataset.repo_id


def generate(cfg: GenerateConfig) -> dict:
    """Write the dataset; returns the summary dict (also printed). One writer per dataset folder: the lock
    sits beside it (LeRobot creates the folder itself), and a second cqnas-datagen is refused naming it."""
    with FolderLock(output_root(cfg), "cqnas-datagen", "--dataset.root", beside=True):
        return _generate(cfg)


def _generate(cfg: GenerateConfig) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    if cfg.suite == "aloha":
        from cqnas_lerobot.data.aloha_generate import generate_aloha

        return generate_aloha(cfg)

    from cqnas_lerobot.envs import MetaWorldEnv, resolve_task

    task = resolve_task(cfg.task)
    root = output_root(cfg)
    config = asdict(cfg)
    progress = check_existing_output(root, cfg, config)
    noise_cfg = get_preset(cfg.noise, cfg.noise_scale)
    if cfg.skill_range is not None:
        noise_cfg.skill_range = list(cfg.skill_range)
        noise_cfg.__post_init__()

    env = MetaWorldEnv(
        task=task,
        obs_type=cfg.obs_type,
        state_type=cfg.state_type,
        cameras=tuple(cfg.cameras) if cfg.pixels else (),
        image_size=cfg.image_size,
        max_episode_steps=cfg.max_episode_steps,
        pixels_as_dict=not cfg.lerobot_format,
        fast_render=not cfg.lerobot_format,
        render_mode="rgb_array" if cfg.pixels else None,
    )
    state_dim = env.observation_space["agent_pos"].shape[0]
    noise = HumanNoise(noise_cfg, action_dim=4)
    max_attempts = cfg.max_attempts or (cfg.num_episodes if cfg.keep_failed else 5 * cfg.num_episodes)
    if progress is not None:
        removed = partial.restore_complete_episodes(root, progress)
        ds = LeRobotDataset.resume(cfg.dataset.repo_id, root=root)
        episodes, attempts = list(progress["episodes"]), progress["attempts"]
        print(
            f"cqnas-datagen: continuing {root}: {len(episodes)} of {cfg.num_episodes} episodes complete"
            + (f" (removed {len(removed)} files of the interrupted episode)" if removed else "")
            + f", next seed {cfg.seed + attempts}",
            flush=True,
        )
    else:
        ds = LeRobotDataset.create(
            cfg.dataset.repo_id,
            fps=env.fps,
            features=dataset_features(cfg, state_dim),
            root=root,
            robot_type=cfg.robot_type,
            use_videos=cfg.use_videos,
        )
        episodes, attempts = [], 0
    chunk_settings = ds.meta.get_chunk_settings()
    partial.one_file_per_episode(ds)
    t0 = time.time()
    interrupted = None
    with _StopFlag() as stop:
        bar = tqdm(total=cfg.num_episodes, initial=len(episodes), desc=f"{task} [{cfg.noise}]", unit="ep",
                   dynamic_ncols=True)  # fmt: skip
        try:
            while len(episodes) < cfg.num_episodes and attempts < max_attempts and stop.signum is None:
                ep_seed = cfg.seed + attempts
                attempts += 1
                obs, _ = env.reset(seed=ep_seed)
                skill = noise.reset(np.random.default_rng([cfg.seed, ep_seed]))
                actions, success = [], False
                while stop.signum is None:
                    action = noise(env.expert_action())
                    next_obs, reward, terminated, truncated, info = env.step(action)
                    success = bool(info["is_success"])
                    frame = {
                        OBS_STATE: obs["agent_pos"],
                        ACTION: action,
                        REWARD: np.array([reward], np.float32),
                        DONE: np.array([terminated or truncated]),
                        SUCCESS: np.array([success]),
                        "task": env.task_description,
                    }
                    if cfg.pixels:
                        pix = obs["pixels"]
                        for cam in cfg.cameras:
                            frame[cfg.image_key(cam)] = pix[cam] if isinstance(pix, dict) else pix
                    ds.add_frame(frame)
                    actions.append(action)
                    obs = next_obs
                    if terminated or truncated:
                        break
                if stop.signum is not None:
                    ds.clear_episode_buffer()
                    break
                if not success and not cfg.keep_failed:
                    ds.clear_episode_buffer()
                    continue
                ds.save_episode()
                episodes.append(
                    {
                        "seed": ep_seed,
                        "skill": skill,
                        "success": success,
                        "length": len(actions),
                        "jerk": action_jerk(np.asarray(actions)),
                    }
                )
                partial.close_episode_files(ds)  # complete on disk now, so a kill -9 keeps it (partial.py)
                partial.write_progress(root, config, episodes, attempts, complete=False)
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.2f}")
        finally:
            bar.close()
            interrupted = stop.signum
            if ds.has_pending_frames():
                ds.clear_episode_buffer()
            done = (len(episodes) >= cfg.num_episodes or attempts >= max_attempts) and not interrupted
            if done:
                ds.meta.update_chunk_settings(**chunk_settings)  # LeRobot's file sizes for later writers
            ds.finalize()
            env.close()
            if episodes and sys.exc_info()[0] is None:
                partial.write_progress(root, config, episodes, attempts, complete=done)

    if not episodes:
        shutil.rmtree(root, ignore_errors=True)
        raise UserError(
            f"no episode was finished{' before the interrupt' if interrupted else ''}; removed the empty {root}"
        )
    summary = {
        "task": task,
        "noise": cfg.noise,
        "noise_scale": cfg.noise_scale,
        "root": str(root),
        "episodes": len(episodes),
        "attempts": attempts,
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "mean_length": float(np.mean([e["length"] for e in episodes])),
        "mean_jerk": float(np.mean([e["jerk"] for e in episodes])),
        "seconds": round(time.time() - t0, 1),
        "interrupted": signal.Signals(interrupted).name if interrupted else None,
        "per_episode": episodes,
    }
    print(
        f"wrote {len(episodes)} episodes to {root}: success {summary['success_rate']:.2f}, "
        f"mean length {summary['mean_length']:.1f}, action jerk {summary['mean_jerk']:.3f}, "
        f"{summary['seconds']} s"
        + (
            f" (stopped by {summary['interrupted']} after {len(episodes)} of {cfg.num_episodes} episodes: "
            f"{partial.UNFINISHED_FIX})"
            if interrupted
            else ""
        )
    )
    if cfg.summary_path:
        Path(cfg.summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(cfg.summary_path).write_text(
            json.dumps({**summary, "config": asdict(cfg)}, indent=2, default=str)
        )
    return summary


def check_existing_output(root: Path, cfg: GenerateConfig, config: dict) -> dict | None:
    """None for a new dataset; the progress record of one this command left unfinished (to continue);
    a one-line refusal for anything else (the folder is never touched then)."""
    if not root.exists():
        return None
    progress = partial.read_progress(root)
    if progress is None:
        raise FileExistsError(
            f"output root {root} already exists and is not a dataset cqnas-datagen can continue (no "
            f"{partial.PROGRESS_FILE}): choose another --dataset.root (or --dataset.repo_id) or delete it"
        )
    done = len(progress["episodes"])
    if progress["complete"] and cfg.num_episodes <= progress["config"]["num_episodes"]:
        raise FileExistsError(
            f"{root} is already a finished dataset of {done} episodes: choose another --dataset.root, or pass "
            f"--num_episodes larger than {done} (and its other arguments) to add episodes to it"
        )
    if changes := partial.config_changes(progress["config"], config):
        was = ", ".join(f"--{k}={progress['config'].get(k)}" for k in changes)
        raise ValueError(
            f"{root} was started with other arguments ({was}): rerun with those to continue it, or choose "
            f"another --dataset.root"
        )
    if not done:  # nothing was finished: start it again from scratch (nothing is lost)
        shutil.rmtree(root)
        return None
    return progress


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    cfg = run_reporting(
        lambda: draccus.parse(config_class=GenerateConfig, args=argv), "cqnas-datagen", SETUP_ERRORS
    )
    try:
        summary = generate(cfg)
    except SETUP_ERRORS as e:
        return report(e, "cqnas-datagen")
    if summary["interrupted"]:
        return 130 if summary["interrupted"] == "SIGINT" else 143
    return 0


if __name__ == "__main__":
    sys.exit(main())
