"""A policy folder is checked before LeRobot opens it (folder_files.py, called by CQNASPolicy.from_pretrained,
so lerobot-eval gets it too): an exported hybrid without its bc_policy/, and a run whose policy/ a kill during
the export left aside, are each named in one line (issue 40)."""

import json
from pathlib import Path

import pytest

from cqnas_lerobot.policy.folder_files import check_policy_folder


def folder(path: Path, config: dict) -> Path:
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(config))
    (path / "model.safetensors").write_bytes(b"weights")
    return path


def refusal(path: Path) -> str:
    with pytest.raises(FileNotFoundError) as info:
        check_policy_folder(path)
    assert "\n" not in str(info.value)
    return str(info.value)


def test_a_hybrid_without_its_bc_policy_names_the_folder_not_a_flag(tmp_path):
    export = folder(tmp_path / "policy", {"type": "cqnas", "bc_policy_path": "bc_policy"})
    text = refusal(export)
    assert f"policy folder {export} lacks bc_policy/" in text and "BC prior hybrid" in text
    assert "--policy.bc_policy_path" not in text  # a flag the user never passed


def test_a_hybrid_whose_bc_policy_lacks_its_weights(tmp_path):
    export = folder(tmp_path / "policy", {"type": "cqnas", "bc_policy_path": "bc_policy"})
    (export / "bc_policy").mkdir()
    (export / "bc_policy" / "config.json").write_text(json.dumps({"type": "act"}))
    assert "lacks bc_policy/model.safetensors" in refusal(export)


def test_a_complete_hybrid_and_a_plain_policy_pass(tmp_path):
    export = folder(tmp_path / "policy", {"type": "cqnas", "bc_policy_path": "bc_policy"})
    folder(export / "bc_policy", {"type": "act"})
    check_policy_folder(export)
    check_policy_folder(folder(tmp_path / "plain", {"type": "cqnas", "bc_policy_path": None}))
    # a BC path that is no export subfolder (a hub id, an outside folder) is BCPrior.load's to check
    check_policy_folder(folder(tmp_path / "outside", {"type": "cqnas", "bc_policy_path": "user/act"}))


def test_a_policy_folder_left_aside_by_a_kill_during_the_export(tmp_path):
    run = tmp_path / "run"
    folder(run / ".old-policy", {"type": "cqnas"})
    text = refusal(run / "policy")
    assert f"policy folder {run / 'policy'} does not exist" in text
    assert f"the export is in {run / '.old-policy'}" in text and "--resume=true" in text
    check_policy_folder(tmp_path / "nothing_here")  # a plain missing path: LeRobot's to say
