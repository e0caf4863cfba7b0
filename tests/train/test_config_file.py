"""<run>/train_config.json is written whole (a temporary file renamed into place) and, on a resume, staged
until the resumed run has saved a checkpoint (issue 40: a full disk left it rewritten to the new budget)."""

import json
from dataclasses import dataclass

import pytest

from cqnas_lerobot.train.config_file import PENDING_NAME, promote_pending, read_json, write_train_config


@dataclass
class Config:
    online_steps: int = 20


def recorded(run) -> dict:
    return json.loads((run / "train_config.json").read_text())


def test_a_resume_stages_its_config_until_a_checkpoint_is_saved(tmp_path):
    write_train_config(tmp_path, Config())
    assert recorded(tmp_path)["online_steps"] == 20 and not (tmp_path / PENDING_NAME).exists()
    staged = write_train_config(tmp_path, Config(online_steps=30), resume=True)
    assert staged.name == PENDING_NAME
    assert recorded(tmp_path)["online_steps"] == 20  # the record: what the checkpoints ran toward
    assert json.loads(staged.read_text())["online_steps"] == 30
    assert promote_pending(tmp_path)  # checkpoint.save_checkpoint does this once a checkpoint is in place
    assert recorded(tmp_path)["online_steps"] == 30 and not promote_pending(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train_config.json"]


def test_a_failed_write_leaves_the_record_whole(tmp_path, monkeypatch):
    import draccus

    write_train_config(tmp_path, Config())

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(draccus, "dump", full)
    with pytest.raises(OSError):
        write_train_config(tmp_path, Config(online_steps=30))
    assert recorded(tmp_path)["online_steps"] == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train_config.json"]


def test_read_json_names_a_truncated_file(tmp_path):
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "train_config.json").write_text("{}")
    config = tmp_path / "train_config.json"
    config.write_text('{"a": 1, "b": ')
    with pytest.raises(ValueError) as info:
        read_json(config, "--config_path")
    text = str(info.value)
    assert text.startswith(f"--config_path={config} is not valid JSON (it ends mid-way: cut short?)")
    assert f"the run's export holds a copy: {tmp_path / 'policy' / 'train_config.json'}" in text
