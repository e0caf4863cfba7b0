"""`--policy.bc_policy_path` gets one line per kind of wrong value (issue 40): a cqnas export, a missing local
folder ("does not exist"), a hub id while offline mode is on; a LeRobot BC policy folder passes."""

import json
from pathlib import Path

import pytest

from cqnas_lerobot.policy.bc_path_check import check_bc_policy_path


def policy_folder(path: Path, policy_type: str) -> Path:
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"type": policy_type}))
    return path


def refusal(path) -> str:
    with pytest.raises(ValueError) as info:
        check_bc_policy_path(str(path))
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"--policy.bc_policy_path={path}")
    return text


def test_a_bc_policy_folder_passes(tmp_path):
    check_bc_policy_path(str(policy_folder(tmp_path / "act", "act")))


def test_a_cqnas_export_names_its_bc_policy_subfolder(tmp_path):
    export = policy_folder(tmp_path / "run" / "policy", "cqnas")
    policy_folder(export / "bc_policy", "act")
    text = refusal(export)
    assert "is a cqnas export" in text
    assert f"--policy.bc_policy_path={export / 'bc_policy'}" in text


def test_a_plain_cqnas_export_says_what_to_pass_instead(tmp_path):
    export = policy_folder(tmp_path / "policy", "cqnas")
    text = refusal(export)
    assert (
        "is a cqnas export" in text
        and f"--policy.path={export}" in text
        and "bc_policy" not in text.split(":", 1)[1]
    )


def test_a_missing_local_folder_does_not_exist(tmp_path):
    text = refusal(tmp_path / "outputs" / "act" / "checkpoints" / "last" / "pretrained_model")
    assert "does not exist" in text and "hub" not in text


def test_a_missing_folder_under_an_existing_one_is_no_hub_id(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    (tmp_path / "outputs").mkdir()
    text = refusal("outputs/act")  # a hub id by its form, but "outputs" is a folder here
    assert "does not exist" in text and "hub" not in text


def test_a_folder_without_config(tmp_path):
    (tmp_path / "empty").mkdir()
    assert "without config.json" in refusal(tmp_path / "empty")


def test_a_hub_id_while_offline_names_offline_mode(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # no local folder of that name
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "cache"))
    import huggingface_hub

    monkeypatch.setattr(huggingface_hub, "try_to_load_from_cache", lambda *a, **k: None)
    text = refusal("someone/act_push")
    assert "offline mode is on (HF_HUB_OFFLINE=1)" in text and "unset HF_HUB_OFFLINE" in text
    assert "does not exist" not in text


def test_a_hub_id_online_is_left_to_lerobot(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    check_bc_policy_path("someone/act_push")
