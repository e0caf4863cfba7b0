"""Never lose a run to a damaged checkpoint (issue 27 item 1): resume goes on from the newest checkpoint that
loads completely, naming the ones it skipped; nothing is rewritten before a restore has succeeded; a fresh
start deletes nothing."""

import hashlib
import os
import shutil
from pathlib import Path

import pytest
from small_run import small_config

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train.cli import train

NEWEST, OLDER = "0000026_0000020", "0000021_0000015"  # what the run below keeps (keep_checkpoints=2)


@pytest.fixture(scope="module")
def finished_run(reach_state_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "run"
    train(small_config(reach_state_dataset, out))
    assert sorted(p.name for p in (out / "checkpoints").iterdir() if p.name != "last") == [OLDER, NEWEST]
    return out


def copy_of(run: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(run, out, symlinks=True)
    return out


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under `folder` (hidden ones too) by its relative path -> sha256."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def test_a_truncated_newest_checkpoint_falls_back_to_the_one_before(
    reach_state_dataset, finished_run, tmp_path, capfd
):
    """The issue's case: `truncate -s 100 <newest>/pretrained_model/model.safetensors`, then --resume=true."""
    out = copy_of(finished_run, tmp_path)
    damaged = out / "checkpoints" / NEWEST
    os.truncate(damaged / ckpt.PRETRAINED_DIR / "model.safetensors", 100)
    before = snapshot(damaged)
    capfd.readouterr()

    summary = train(small_config(reach_state_dataset, out, resume=True, online_steps=30))
    log = capfd.readouterr().err
    # one line names the skipped checkpoint, why, and where it went
    line = next(x for x in log.splitlines() if "skipped" in x)
    assert NEWEST in line and "model.safetensors is 100 bytes" in line
    assert str(out / "damaged_checkpoints") in line
    assert f"resumed from {out / 'checkpoints' / OLDER} at update 21, env step 15" in log
    # the run went on from the older checkpoint to the new budget: 6 offline + 30 online updates
    assert summary["updates"] == 36 and summary["online_steps"] == 30
    # the damaged checkpoint was moved aside untouched, not deleted (nor left where pruning would keep it)
    assert snapshot(out / "damaged_checkpoints" / NEWEST) == before
    assert ckpt.latest_checkpoint(out).name == "0000036_0000030"


def test_nothing_is_rewritten_until_a_restore_succeeds_and_a_fresh_start_deletes_nothing(
    reach_state_dataset, finished_run, tmp_path, capfd
):
    out = copy_of(finished_run, tmp_path)
    os.truncate(out / "checkpoints" / NEWEST / ckpt.PRETRAINED_DIR / "model.safetensors", 100)
    os.truncate(out / "checkpoints" / OLDER / ckpt.BUFFER_FILE, 1000)  # a buffer cut short (was BadZipFile)
    before = snapshot(out)
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}

    # no checkpoint loads: refused in one line naming both and why, with the run folder as it was
    with pytest.raises(UserError) as refused:
        train(small_config(reach_state_dataset, out, resume=True, online_steps=40))
    message = str(refused.value)
    assert "\n" not in message and "--allow_fresh_start=true" in message
    assert f"{NEWEST}: pretrained_model/model.safetensors is 100 bytes" in message
    assert f"{OLDER}: online_buffer.npz is 1000 bytes" in message
    assert snapshot(out) == before  # train_config.json included: not rewritten to the new budget
    assert all(p.stat().st_mtime_ns == t for p, t in mtimes.items())

    # following the advice: a fresh start, with everything the earlier run left moved aside, not deleted
    capfd.readouterr()
    summary = train(small_config(reach_state_dataset, out, resume=True, allow_fresh_start=True))
    log = capfd.readouterr().err
    assert summary["updates"] == 26 and summary["online_steps"] == 20
    (aside,) = out.glob("before_fresh_start_*")
    line = next(x for x in log.splitlines() if "starting from scratch" in x)
    assert str(aside) in line and "checkpoints" in line and "policy" in line
    moved = snapshot(aside)
    assert moved == before, set(before) ^ set(moved)  # byte for byte: checkpoints, policy/, logs, config
