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


def test_unknown_flag_is_one_line_with_exit_code_1(monkeypatch, capsys):
    code, out, err = run_main(
        monkeypatch, capsys, ["--policy.type=cqnas", "--no_such_flag=1", "--batch_sise=8"]
    )
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and not out  # not the ~480-line usage
    line = last_line(err)
    assert line.startswith("cqnas-train: error: unrecognized arguments: --no_such_flag=1 --batch_sise=8")
    assert "did you mean --batch_size?" in line and "`cqnas-train --help` lists every option" in line


def test_truncated_train_config_names_the_file_and_json(monkeypatch, capsys, tmp_path):
    config = tmp_path / "run" / "train_config.json"
    config.parent.mkdir()
    config.write_text('{\n  "dataset": {\n    "repo_id": "local/reach",\n    "root": "outputs/da')
    before = config.read_text()
    code, _, err = run_main(monkeypatch, capsys, [f"--config_path={config}", "--resume=true"])
    assert code == 1 and "Traceback" not in err
    line = last_line(err)
    assert line.startswith(f"cqnas-train: error: --config_path={config} is not valid JSON (it ends mid-way")
    assert "(line 4, column 13)" in line
    assert config.read_text() == before  # nothing rewritten


def test_a_negative_bc_preference_names_the_field_and_value(monkeypatch, capsys):
    code, _, err = run_main(monkeypatch, capsys, ["--policy.type=cqnas", "--policy.bc_preference=-1"])
    assert code == 1
    assert last_line(err) == "cqnas-train: error: `bc_preference` must be >= 0, got -1.0."


def test_datagen_help_lists_each_option_once_with_its_text(capsys):
    assert datagen.main(["--help"]) == 0
    out = capsys.readouterr().out
    options = [line.split()[0] for line in out.splitlines() if line.startswith("  --")]
    assert len(options) == len(set(options)), options
    assert "--dataset" not in options  # draccus's "Config file for dataset" beside the --dataset.* options
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  --")}
    assert "Episodes to write" in lines["--num_episodes"] and "(default: 20)" in lines["--num_episodes"]
    assert "Preset name: clean | noisy | very_noisy" in lines["--noise"]
    assert "--dataset.root" in lines and all(len(line.split()) > 2 for line in lines.values())


def test_datagen_unknown_flag_is_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        datagen.main(["--num_episode=3"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 1 and len(err.strip().splitlines()) == 1
    assert last_line(err).startswith("cqnas-datagen: error: unrecognized arguments: --num_episode=3")
    assert "did you mean --num_episodes?" in err


def test_read_only_output_dir_is_one_line_before_any_work(monkeypatch, capsys, tmp_path):
    import errno

    from cqnas_lerobot import run_lock

    def read_only(path, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(run_lock, "open", read_only, raising=False)  # the lock file: the first write
    out = tmp_path / "ro" / "run"
    code, stdout, err = run_main(
        monkeypatch, capsys, ["--policy.type=cqnas", "--policy.push_to_hub=false", f"--output_dir={out}"]
    )
    assert code == 1 and "Traceback" not in err and "run folder" not in stdout
    assert last_line(err) == (
        f"cqnas-train: error: --output_dir={out} cannot be written (read-only file system: {out / '.cqnas.lock'}): "
        f"make it writable, or choose another --output_dir"
    )
    assert not (tmp_path / "ro").exists()
