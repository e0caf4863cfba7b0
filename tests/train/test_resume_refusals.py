"""Issue 40's resume cases on one tiny finished run (reach-v3 state, 6 offline updates + 20 env steps): another
architecture flag or another --dataset.episodes is refused in one line before any weight is read, the folder
untouched; a copied run folder resumed through its own train_config.json resumes the copy, never the original;
a full disk during a checkpoint write is one line and the run resumes after it; a kill during the export is
put right, and said, at the next start."""

import dataclasses
import errno
import hashlib
import json
import shutil
import sys
from pathlib import Path

import pytest
from small_run import TINY_POLICY, small_config

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import cli
from cqnas_lerobot.train.cli import train

CHECKPOINTS = ["0000021_0000015", "0000026_0000020"]


@pytest.fixture(scope="module")
def finished_run(reach_state_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "run"
    train(small_config(reach_state_dataset, out))
    return out


def copy_of(run: Path, tmp_path: Path, name: str = "run") -> Path:
    out = tmp_path / name
    shutil.copytree(run, out, symlinks=True)
    return out


def snapshot(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def checkpoints(run: Path) -> list[str]:
    return sorted(p.name for p in (run / "checkpoints").iterdir() if p.name != "last")


def run_main(monkeypatch, capsys, argv: list[str]) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *argv])
    code = 0
    try:
        cli.main()
    except SystemExit as exit_info:
        code = exit_info.code
    out, err = capsys.readouterr()
    return code, out, err


def test_another_architecture_flag_is_refused_before_loading_weights(reach_state_dataset, finished_run):
    before = snapshot(finished_run)
    policy = CQNASConfig(**{**TINY_POLICY, "hidden_dim": 64, "levels": 2})
    with pytest.raises(UserError) as refused:
        train(small_config(reach_state_dataset, finished_run, resume=True, policy=policy))
    text = str(refused.value)
    assert "\n" not in text
    assert text.startswith("--resume=true with --policy.levels=2, --policy.hidden_dim=64, but checkpoint ")
    assert "a network built with --policy.levels=3, --policy.hidden_dim=32" in text
    assert "drop those flags" in text
    assert snapshot(finished_run) == before


def test_another_episode_selection_is_refused(reach_state_dataset, finished_run):
    before = snapshot(finished_run)
    fewer = dataclasses.replace(reach_state_dataset, episodes=[0, 1, 2])
    with pytest.raises(UserError) as refused:
        train(small_config(fewer, finished_run, resume=True))
    text = str(refused.value)
    assert text.startswith("--resume=true with --dataset.episodes=[0,1,2], but the run was trained with ")
    assert "--dataset.episodes=null" in text and str(finished_run / "train_config.json") in text
    assert snapshot(finished_run) == before  # train_config.json does not record the new selection


def test_a_copied_run_resumes_into_the_copy(finished_run, tmp_path, monkeypatch, capsys):
    copy = copy_of(finished_run, tmp_path, "copy")
    original = snapshot(finished_run)
    code, out, err = run_main(
        monkeypatch,
        capsys,
        [f"--config_path={copy / 'train_config.json'}", "--resume=true", "--online_steps=25"],
    )
    assert code == 0, err
    assert f"cqnas-train: --config_path={copy / 'train_config.json'} is in the run folder {copy}" in err
    assert f"resuming {copy} (pass --output_dir={finished_run} to resume that folder instead)" in err
    assert f"cqnas-train: run folder {copy}" in out
    assert checkpoints(copy) == ["0000026_0000020", "0000031_0000025"]
    assert snapshot(finished_run) == original  # the original: untouched
    assert json.loads((copy / "train_config.json").read_text())["output_dir"] == str(copy)


def test_a_full_disk_during_a_checkpoint_write_is_one_line_and_the_run_resumes(
    finished_run, tmp_path, monkeypatch, capsys
):
    run = copy_of(finished_run, tmp_path)
    (run / "train_config.json").write_text(  # as if trained in this folder
        json.dumps({**json.loads((run / "train_config.json").read_text()), "output_dir": str(run)}, indent=2)
    )

    def full(path, **arrays):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    before = json.loads((run / "train_config.json").read_text())["online_steps"]
    real_savez = ckpt.np.savez
    monkeypatch.setattr(ckpt.np, "savez", full)
    args = [f"--config_path={run / 'train_config.json'}", "--resume=true", "--online_steps=30"]
    code, _, err = run_main(monkeypatch, capsys, args)
    assert code == 1 and "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith(
        f"cqnas-train: error: could not write checkpoint 0000031_0000025 in {run / 'checkpoints'} (no space "
        f"left on device): free space there"
    )
    assert (
        f"`cqnas-train --config_path={run / 'train_config.json'} --resume=true` (it goes on from 0000026_0000020)"
        in line
    )
    assert checkpoints(run) == CHECKPOINTS and not list((run / "checkpoints").glob(".tmp-*"))
    # whole, and still the budget its checkpoints ran toward: the new one is staged until a checkpoint is saved
    assert json.loads((run / "train_config.json").read_text())["online_steps"] == before
    monkeypatch.setattr(ckpt.np, "savez", real_savez)

    code, out, err = run_main(monkeypatch, capsys, args)
    assert code == 0, err
    assert "resumed from" in err and "0000026_0000020" in err
    assert checkpoints(run)[-1] == "0000036_0000030"
    assert json.loads((run / "train_config.json").read_text())["online_steps"] == 30


def test_a_kill_during_the_export_is_repaired_at_the_next_start(
    reach_state_dataset, finished_run, tmp_path, capfd
):
    run = copy_of(finished_run, tmp_path)
    (run / "policy").rename(run / ".old-policy")  # killed between the two renames of the export
    (run / ".tmp-policy").mkdir()  # ... with the new export not complete
    (run / ".tmp-policy" / "config.json").write_text("{}")
    capfd.readouterr()
    train(small_config(reach_state_dataset, run, resume=True))
    err = capfd.readouterr().err
    assert (
        f"cqnas-train: {run / 'policy'} was missing (a stop while the export was replaced): put the previous export back from .old-policy/"
        in err
    )
    assert f"deleted {run / '.tmp-policy'} (an unfinished export" in err
    assert (run / "policy" / "model.safetensors").is_file()
    assert not (run / ".old-policy").exists() and not (run / ".tmp-policy").exists()
