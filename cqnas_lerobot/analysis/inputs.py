"""Small inputs for notebooks/demo_analysis.ipynb: drawer-open datasets of the three noise presets (84x84
camera + state, written by cqnas-datagen from datasets_cfg/metaworld_<preset>.yaml) and a few tiny
state-only cqnas-train runs that differ only in their seed.

    roots = make_datasets("outputs/nb", episodes=10)
    runs = make_runs("outputs/nb", roots["noisy"], seeds=[0, 1])

notebooks/make_demo_analysis_inputs.py is the command line; the notebook test calls these with smaller sizes.
Existing outputs are kept, so a second call only adds what is missing.
"""

from __future__ import annotations

from pathlib import Path

PRESETS = ("clean", "noisy", "very_noisy")
PRESET_FILE = "metaworld_{}.yaml"
CONFIG_DIR = Path(__file__).resolve().parents[2] / "datasets_cfg"


def dataset_root(out: str | Path, preset: str) -> Path:
    return Path(out) / "datasets" / preset


def run_root(out: str | Path, seed: int) -> Path:
    return Path(out) / "runs" / f"seed{seed}"


def make_datasets(
    out: str | Path,
    episodes: int = 10,
    max_steps: int = 200,
    presets: tuple[str, ...] = PRESETS,
    cameras: tuple[str, ...] | None = None,
    task: str | None = None,
    seed: int = 0,
    state_only: tuple[str, ...] = (),
) -> dict[str, Path]:
    """One dataset per preset under <out>/datasets/<preset>, generated as
    `cqnas-datagen --config_path=datasets_cfg/metaworld_<preset>.yaml --num_episodes=... --dataset.root=...`.
    The presets share the env seeds (episode e resets with seed + e), so episode e of each preset starts
    from the same scene. cameras / task override the preset's (None: keep); presets in `state_only` are
    written without cameras (much faster: no rendering, no video encoding)."""
    import draccus

    from cqnas_lerobot.datagen.cli import generate
    from cqnas_lerobot.datagen.config import GenerateConfig

    roots: dict[str, Path] = {}
    for preset in presets:
        root = dataset_root(out, preset)
        roots[preset] = root
        if (root / "meta" / "info.json").is_file():
            continue
        args = [
            f"--config_path={CONFIG_DIR / PRESET_FILE.format(preset)}",
            f"--num_episodes={episodes}",
            f"--max_episode_steps={max_steps}",
            f"--seed={seed}",
            f"--dataset.repo_id=local/nb_{preset}",
            f"--dataset.root={root}",
        ]
        if task is not None:
            args.append(f"--task={task}")
        cfg = draccus.parse(GenerateConfig, args=args)
        if preset in state_only:
            cfg.obs_type, cfg.cameras, cfg.dataset.camera_keys = "state", [], []
        elif cameras is not None:
            cfg.cameras = list(cameras)
            cfg.dataset.camera_keys = list(cameras)
        generate(cfg)
    return roots


def make_runs(
    out: str | Path,
    dataset: str | Path,
    seeds: list[int] | tuple[int, ...] = (0, 1),
    offline_steps: int = 200,
    online_steps: int = 400,
    eval_freq: int = 100,
    eval_episodes: int = 4,
    episode_length: int = 150,
    hidden_dim: int = 128,
    batch_size: int = 64,
    action_sequence: int = 4,
    task: str = "drawer-open-v3",
) -> list[Path]:
    """State-only cqnas-train runs <out>/runs/seed<s> on `dataset` (a local dataset folder; its cameras are
    not read), one per seed, otherwise identical: the settings of policies/demo_state.json, made small."""
    from cqnas_lerobot.data.dataset_config import DatasetConfig
    from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
    from cqnas_lerobot.policy import CQNASConfig
    from cqnas_lerobot.train.cli import train
    from cqnas_lerobot.train.config import CQNASTrainConfig

    runs = []
    for seed in seeds:
        run = run_root(out, seed)
        runs.append(run)
        if (run / "summary.json").is_file():
            continue
        cfg = CQNASTrainConfig(
            dataset=DatasetConfig(
                repo_id=f"local/{Path(dataset).name}",
                root=str(dataset),
                camera_keys=[],
                success_from="column",
            ),
            env=CQNASMetaWorldEnvConfig(task=task, obs_type="state", episode_length=episode_length),
            policy=CQNASConfig(
                frame_stack=1,
                action_sequence=action_sequence,
                hidden_dim=hidden_dim,
                feature_dim=64,
                device="cpu",
                push_to_hub=False,
            ),
            output_dir=run,
            offline_steps=offline_steps,
            online_steps=online_steps,
            batch_size=batch_size,
            eval_freq=eval_freq,
            eval_episodes=eval_episodes,
            video_episodes=0,
            log_freq=max(1, min(25, offline_steps // 4 or 1)),
            seed=seed,
            num_threads=1,
        )
        train(cfg)
    return runs
