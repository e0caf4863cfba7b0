"""A kill during the export never leaves a run without its policy/ (issue 40): the previous export is renamed
aside and deleted only once the new one is in place; what a kill in between leaves is put right, and said, at
the next start (`--resume=true`, resume.check_resume -> export.repair_export)."""

import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from cqnas_lerobot.train import export
from cqnas_lerobot.train.resume import repair_run_folder

SUMMARY = dict(task="reach-v3", dataset="d", episodes=1, demos=1, offline_steps=1, online_steps=1, K=2, L=3, B=5,
               offline_success=0.0, final_success=0.0, eval_episodes=1, eval_seed=0)  # fmt: skip


@dataclass
class TinyConfig:
    online_steps: int = 1


class Saves:
    """Stands for the policy and its processors: save_pretrained writes one file."""

    def __init__(self, name: str, text: str):
        self.name, self.text = name, text

    def save_pretrained(self, folder: Path) -> None:
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / self.name).write_text(self.text)


class Killed(BaseException):
    """What SIGKILL does to the process at that point: nothing after it runs."""


def do_export(out: Path, version: str) -> Path:
    parts = (Saves("model.safetensors", version), Saves("pre.json", version), Saves("post.json", version))
    return export.export_policy(out, *parts, TinyConfig(), SUMMARY)


def kill_at_replace(monkeypatch, call: int) -> None:
    """os.replace in export.py raises Killed at its `call`-th call (1: the old policy/ set aside, 2: the new
    one put in place)."""
    real, calls = os.replace, []

    def replace(src, dst):
        calls.append(src)
        if len(calls) == call:
            raise Killed
        return real(src, dst)

    monkeypatch.setattr(export.os, "replace", replace)


def weights(folder: Path) -> str:
    return (folder / "model.safetensors").read_text()


@pytest.fixture
def run(tmp_path) -> Path:
    run = tmp_path / "run"
    do_export(run / "policy", "old")
    return run


def test_export_replaces_and_leaves_nothing_hidden(run):
    do_export(run / "policy", "new")
    assert weights(run / "policy") == "new"
    assert sorted(p.name for p in run.iterdir()) == ["policy"]


def test_a_kill_after_the_new_export_was_written_puts_it_in_place_at_the_next_start(run, monkeypatch, capsys):
    kill_at_replace(monkeypatch, call=2)  # the old one is aside, the new one complete but not in place
    with pytest.raises(Killed):
        do_export(run / "policy", "new")
    monkeypatch.undo()
    assert (
        not (run / "policy").exists() and weights(run / ".old-policy") == "old"
    )  # the old one still on disk

    repair_run_folder(run)
    err = capsys.readouterr().err
    assert weights(run / "policy") == "new"
    assert sorted(p.name for p in run.iterdir()) == ["policy"]
    assert f"cqnas-train: {run / 'policy'} was missing" in err and "put the complete new export" in err


def test_a_kill_while_the_new_export_is_written_keeps_the_old_one(run, monkeypatch, capsys):
    class KilledAtTheCard:  # the model card is the export's last file
        def format(self, **_):
            raise Killed

    monkeypatch.setattr(export, "CARD", KilledAtTheCard())
    with pytest.raises(Killed):
        do_export(run / "policy", "new")
    monkeypatch.undo()
    assert weights(run / "policy") == "old"  # the old export is set aside only once the new one is complete
    assert (run / ".tmp-policy" / "model.safetensors").is_file()
    repair_run_folder(run)
    assert "deleted" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == ["policy"] and weights(run / "policy") == "old"


def test_a_policy_set_aside_with_no_complete_new_one_comes_back(run, capsys):
    os.replace(
        run / "policy", run / ".old-policy"
    )  # the state the old code's order could not leave, for safety
    (run / ".tmp-policy").mkdir()
    repair_run_folder(run)
    assert weights(run / "policy") == "old"
    assert "put the previous export back from .old-policy/" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == ["policy"]
