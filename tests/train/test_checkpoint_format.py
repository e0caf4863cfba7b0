"""Checkpoints that cannot run code: the training state is safetensors + JSON; a checkpoint of an older
cqnas-train (a pickled `training_state.pt`) is refused in one line, never read."""

import random
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from small_run import RUN_FLAGS, TINY_POLICY, small_config

from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import cli

LEGACY_FILE = "training_state.pt"  # how cqnas-train stored the training state before (a torch.save pickle)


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


def test_a_pickle_that_would_run_code_is_not_run(reach_state_dataset, tmp_path, monkeypatch, capfd):
    out, marker = tmp_path / "run", tmp_path / "pwned"
    folder = out / "checkpoints" / "0000010_0000000"
    folder.mkdir(parents=True)
    state = {"update": 10, "env_step": 0, "online_episodes": 0, "online_successes": 0, "evals": []}
    torch.save({"state": state, "optimizer": {}, "rng": CreatesAFile(marker)}, folder / LEGACY_FILE)
    (folder.parent / "last").symlink_to(folder.name)  # as an older cqnas-train left it

    code, err = run_main(monkeypatch, capfd, cli_args(reach_state_dataset, out, "--resume=true"))
    assert not marker.exists()  # the pickle's code never ran
    assert code == 1 and len(lines(err)) == 1, err  # refused in one line, no traceback
    line = err.strip()
    assert line.startswith("cqnas-train: error: ") and str(folder) in line
    assert "does not read" in line and f"--policy.path={folder / ckpt.PRETRAINED_DIR}" in line
    assert (folder / LEGACY_FILE).is_file()  # nothing deleted either


def to_legacy_format(folder: Path, trainer) -> None:
    """Rewrite a checkpoint as an older cqnas-train wrote it: torch.save of the state, the optimizer's state
    dict and the RNG states (the pickle), no training_state/ folder and no manifest."""
    from cqnas_lerobot.train.checkpoint_manifest import MANIFEST_FILE

    trainer.restore(folder)
    legacy = {
        "state": trainer.state.state_dict()["state"],
        "optimizer": trainer.optimizer.state_dict(),
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy_global": np.random.get_state(),
            "python": random.getstate(),
            "np_rng": trainer.state.rng.bit_generator.state,
        },
    }
    torch.save(legacy, folder / ckpt.LEGACY_STATE_FILE)
    shutil.rmtree(folder / ckpt.TRAINING_STATE_DIR)
    (folder / MANIFEST_FILE).unlink()


def test_an_old_checkpoint_is_refused_before_anything_is_written(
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
    to_legacy_format(newest, reference)
    config_before = (out / "train_config.json").read_bytes()
    code, err = run_main(
        monkeypatch, capfd, ["--config_path=" + str(out / "train_config.json"), "--resume=true"]
    )
    assert code == 1 and len(lines(err)) == 1 and "does not read" in err, err
    assert (out / "train_config.json").read_bytes() == config_before  # refused before anything was written
    assert (newest / ckpt.LEGACY_STATE_FILE).is_file()
