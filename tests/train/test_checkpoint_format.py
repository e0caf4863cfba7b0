"""Checkpoints that cannot run code (issue 30): the training state is safetensors + JSON; an old pickled
`training_state.pt` is refused in one line, and converted once (without unpickling code) only with
--trust_checkpoint=true; the conversion keeps the exact state."""

import json
import random
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import cli
from cqnas_lerobot.train.config import CQNASTrainConfig

LEGACY_FILE = "training_state.pt"  # how cqnas-train stored the training state before (a torch.save pickle)
TINY_POLICY = dict(
    frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False
)
RUN_FLAGS = dict(
    offline_steps=6, online_steps=20, batch_size=8, eval_episodes=1, video_episodes=0, save_freq=5,
    log_freq=1000, seed=5,
)  # fmt: skip


def small_config(dataset, out, **overrides) -> CQNASTrainConfig:
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=15)
    kwargs = dict(dataset=dataset, env=env, policy=CQNASConfig(**TINY_POLICY), output_dir=out, **RUN_FLAGS)
    return CQNASTrainConfig(**{**kwargs, **overrides})


def cli_args(dataset, out, *extra: str) -> list[str]:
    ds = dataset
    return [
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--env.task=reach-v3", "--env.obs_type=state",
        "--env.episode_length=15", "--policy.type=cqnas", *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items()],
        f"--output_dir={out}", *[f"--{k}={v}" for k, v in RUN_FLAGS.items()], *extra,
    ]  # fmt: skip


def run_main(monkeypatch, capfd, argv: list[str]) -> tuple[int, str]:
    capfd.readouterr()  # what earlier steps printed
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *argv])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    return exit_info.value.code, capfd.readouterr().err


def lines(text: str) -> list[str]:
    """The lines printed, but INFO log lines (in this process, logging set up by an earlier Trainer shows
    LeRobot's plugin import; a fresh cqnas-train process prints none before its setup)."""
    return [line for line in text.splitlines() if line.strip() and not line.startswith("INFO ")]


class CreatesAFile:
    """Unpickled, it would create `path`: what a hostile run folder could make any code do."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


@pytest.mark.parametrize("trust", [False, True], ids=["default", "trust_checkpoint"])
def test_a_pickle_that_would_run_code_is_not_run(reach_state_dataset, tmp_path, monkeypatch, capfd, trust):
    out, marker = tmp_path / "run", tmp_path / "pwned"
    folder = out / "checkpoints" / "0000010_0000000"
    folder.mkdir(parents=True)
    state = {"update": 10, "env_step": 0, "online_episodes": 0, "online_successes": 0, "evals": []}
    torch.save({"state": state, "optimizer": {}, "rng": CreatesAFile(marker)}, folder / LEGACY_FILE)
    (folder.parent / "last").symlink_to(folder.name)  # as an older cqnas-train left it

    extra = ["--resume=true", *(["--trust_checkpoint=true"] if trust else [])]
    code, err = run_main(monkeypatch, capfd, cli_args(reach_state_dataset, out, *extra))
    assert not marker.exists()  # the pickle's code never ran
    assert code == 1 and len(lines(err)) == 1, err  # refused in one line, no traceback
    line = err.strip()
    assert line.startswith("cqnas-train: error: ") and str(folder) in line
    if trust:  # read with the weights-only unpickler: it holds more than tensors and numbers
        assert "cannot be converted" in line and "--policy.path=" in line
    else:
        assert "pickle" in line and "--trust_checkpoint=true" in line
    assert (folder / LEGACY_FILE).is_file()  # nothing deleted either


def to_legacy_format(folder: Path, trainer) -> None:
    """Rewrite a checkpoint as an older cqnas-train wrote it: torch.save of the state, the optimizer's state
    dict and the RNG states (the pickle), no training_state/ folder and no manifest."""
    from cqnas_lerobot.train.checkpoint_manifest import MANIFEST_FILE

    trainer.restore(folder)
    legacy = {
        "state": trainer.state,
        "optimizer": trainer.optimizer.state_dict(),
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy_global": np.random.get_state(),
            "python": random.getstate(),
            "np_rng": trainer.rng.bit_generator.state,
        },
    }
    torch.save(legacy, folder / ckpt.LEGACY_STATE_FILE)
    shutil.rmtree(folder / ckpt.TRAINING_STATE_DIR)
    (folder / MANIFEST_FILE).unlink()


def test_an_old_checkpoint_is_converted_once_when_trusted_and_resumes_exactly(
    reach_state_dataset, tmp_path, monkeypatch, capfd
):
    from cqnas_lerobot.train.checkpoint_manifest import damage

    out = tmp_path / "run"
    cli.train(small_config(reach_state_dataset, out))  # 26 updates, 20 env steps
    newest = ckpt.latest_checkpoint(out)
    assert newest.name == "0000026_0000020" and damage(newest) is None
    for name in ("optimizer_state.safetensors", "optimizer_param_groups.json", "rng_state.safetensors",
                 "run_state.json"):  # fmt: skip
        assert (newest / ckpt.TRAINING_STATE_DIR / name).is_file(), name

    reference = cli.Trainer(small_config(reach_state_dataset, out, resume=True))
    reference.restore(newest)
    expected = {
        "state": json.loads(json.dumps(reference.state)),
        "optimizer": reference.optimizer.state_dict()["state"],
        "torch_rng": torch.get_rng_state(),
        "np_global": np.random.get_state()[1].copy(),
        "python": random.getstate(),
        "np_rng": reference.rng.bit_generator.state,
    }
    to_legacy_format(newest, reference)
    config_before = (out / "train_config.json").read_bytes()

    code, err = run_main(
        monkeypatch, capfd, ["--config_path=" + str(out / "train_config.json"), "--resume=true"]
    )
    assert code == 1 and len(lines(err)) == 1 and "--trust_checkpoint=true" in err, err
    assert (out / "train_config.json").read_bytes() == config_before  # refused before anything was written

    # trusted: converted in place, then restored from the new files to the same state
    trainer = cli.Trainer(small_config(reach_state_dataset, out, resume=True, trust_checkpoint=True))
    random.seed(0), np.random.seed(0), torch.manual_seed(0)  # the restore must bring the RNGs back
    trainer.resume()
    assert not (newest / ckpt.LEGACY_STATE_FILE).exists() and damage(newest) is None
    assert "converted" in capfd.readouterr().err
    assert trainer.state == expected["state"]
    assert trainer.rng.bit_generator.state == expected["np_rng"]
    assert torch.equal(torch.get_rng_state(), expected["torch_rng"])
    assert np.array_equal(np.random.get_state()[1], expected["np_global"])
    assert random.getstate()[:2] == expected["python"][:2]
    for index, state in expected["optimizer"].items():
        for key, value in state.items():
            torch.testing.assert_close(
                trainer.optimizer.state_dict()["state"][index][key], value, rtol=0, atol=0
            )

    # and the CLI goes on from it, as from any checkpoint; the trust is not written into the run's config
    summary = cli.train(small_config(reach_state_dataset, out, resume=True, online_steps=30))
    assert summary["updates"] == 36 and summary["online_steps"] == 30
    assert json.loads((out / "train_config.json").read_text())["trust_checkpoint"] is False
