"""Bad input to the console scripts ends with one line that says why (the config's own check, not draccus's
"Couldn't instantiate class ..."), a non-zero exit and no traceback; `--help` shows the CQN-AS options."""

import sys

import pytest

from cqnas_lerobot.datagen import cli as datagen
from cqnas_lerobot.train import cli


def run_main(monkeypatch, capsys, argv: list[str]) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *argv])  # the config reads --policy.path from argv
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def last_line(text: str) -> str:
    return [line for line in text.splitlines() if line.strip()][-1]


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["--policy.action_sequence=0"], "`action_sequence` must be >= 1, got 0"),
        (
            ["--policy.backup=two_step"],
            "`backup` must be one of ('one_step', 'n_step', 'chunked'), got 'two_step'",
        ),
        (["--env.task=door-smash-v3"], "Unknown Meta-World task 'door-smash-v3'"),
        (["--batch_size=abc"], "`batch_size`: Couldn't parse 'abc' into an int"),
    ],
)
def test_config_errors_end_with_their_reason(monkeypatch, capsys, args, reason):
    code, out, err = run_main(monkeypatch, capsys, ["--policy.type=cqnas", *args])
    assert code == 1
    assert reason in last_line(err), err
    assert last_line(err).startswith("cqnas-train: error: ")
    assert "Traceback" not in err and "Couldn't instantiate" not in err


def test_missing_dataset_root_after_the_run_folder_is_named(monkeypatch, capsys, tmp_path):
    missing, run = tmp_path / "no_such_dataset", tmp_path / "run"
    code, out, err = run_main(
        monkeypatch,
        capsys,
        [
            "--policy.type=cqnas",
            "--policy.push_to_hub=false",
            f"--dataset.root={missing}",
            f"--output_dir={run}",
        ],
    )
    assert code == 1
    assert out.splitlines()[0] == f"cqnas-train: run folder {run}"  # printed first, before any work
    line = last_line(err)
    assert f"DatasetConfig.root='{missing}' does not exist" in line
    assert "hub" not in line and "offline" not in line.lower()  # a local root is not about the hub
    assert "Traceback" not in err


def test_help_lists_the_policy_options_and_policy_path(monkeypatch, capsys):
    code, out, _ = run_main(monkeypatch, capsys, ["--help"])
    assert code == 0
    for option in ("--policy.action_sequence", "--policy.levels", "--policy.backup", "--policy.path",
                   "--keep_checkpoints", "--allow_fresh_start"):  # fmt: skip
        assert option in out, option


def test_datagen_config_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        datagen.main(["--num_episodes=0"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 1
    assert last_line(err) == "cqnas-datagen: error: num_episodes=0 must be >= 1"
    assert "Traceback" not in err
