"""Setup checks of issue 27 item 5: numeric flags that count or divide are refused before any folder is made;
`--help` gives one clean line per option; NaN in the data (not in its stats) is found before the first step
under lerobot-train as under cqnas-train; a policy folder without its weights is named in one line; an ACT
folder given to cqnas-train with `--policy.*` overrides is called what it is."""

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from dataset_factory import write_dataset
from lerobot.configs import FeatureType, PolicyFeature

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import DatasetValidationError, load_dataset
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.train import cli, cli_args

TINY = dict(frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False)
FEATURES = dict(
    input_features={"observation.state": PolicyFeature(FeatureType.STATE, (7,))},
    output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
)


def run_main(monkeypatch, capsys, argv: list[str]) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *argv])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def last_line(text: str) -> str:
    return [line for line in text.splitlines() if line.strip()][-1]


@pytest.mark.parametrize(
    ("flag", "reason"),
    [
        ("--log_freq=0", "--log_freq=0 must be >= 1 (log the losses every N updates; 1 logs every update)"),
        ("--eval_n_envs=0", "--eval_n_envs=0 must be >= 1"),
        ("--video_episodes=-1", "--video_episodes=-1 must be >= 0"),
        ("--seed=-1", "--seed=-1 must be >= 0 (numpy and gymnasium take non-negative seeds)"),
        ("--utd_ratio=inf", "--utd_ratio=inf must be a number > 0"),
        ("--dataset.image_size=0", "DatasetConfig.image_size=0 must be >= 1"),
    ],
)
def test_numeric_flags_are_refused_before_a_run_folder_exists(monkeypatch, capsys, tmp_path, flag, reason):
    """--log_freq=0 divided by zero after update 1, in a run folder that then blocked the rerun."""
    run = tmp_path / "run"
    args = ["--policy.type=cqnas", "--policy.push_to_hub=false", f"--dataset.root={tmp_path / 'none'}",
            f"--output_dir={run}", flag]  # fmt: skip
    code, out, err = run_main(monkeypatch, capsys, args)
    assert code == 1
    assert last_line(err).startswith("cqnas-train: error: ") and reason in last_line(err), err
    assert "Traceback" not in err and "run folder" not in out
    assert not run.exists()


def test_help_prints_one_clean_line_per_option(capsys):
    """draccus took `require_demos: Refuse a dataset ...` in the class docstring for the field and printed
    the class body below it (~80 lines of source) as that option's help."""
    with pytest.raises(SystemExit):
        cli_args.parse_train_config(["--help"])
    out = capsys.readouterr().out
    lines = out.splitlines()
    options = [i for i, line in enumerate(lines) if line.startswith("  --")]
    assert len(options) > 100
    for i in options:  # the next line is another option, a blank line or a group title: nothing wraps
        following = lines[i + 1] if i + 1 < len(lines) else ""
        assert following.startswith("  --") or not following.startswith("   "), (lines[i], following)
    for code in ("def __post_init__", "raise ValueError", "field(default_factory", "type: ignore", "TODO"):
        assert code not in out, code
    by_option = {line.split()[0]: line for line in (lines[i] for i in options)}
    assert "Polyak rate of the target critic" in by_option["--policy.critic_target_tau"]
    assert "Refuse a dataset in which no episode is successful" in by_option["--policy.require_demos"]
    assert '"action_sequence" (CQN-AS) or "cqn"' in by_option["--policy.critic"]
    assert "log losses every this many updates (default: 50)" in by_option["--log_freq"]
    assert len(lines) < 200  # was ~500


@pytest.fixture(scope="module")
def nan_in_data_only(tmp_path_factory) -> Path:
    """A dataset whose data file holds a NaN action (episode 1) that its stats do not show: the file was
    edited after the stats were computed."""
    root = write_dataset(tmp_path_factory.mktemp("nan_data") / "ds", [5, 6, 4], camera=None)
    (path,) = sorted((root / "data").glob("*/*.parquet"))
    table = pq.read_table(path)
    actions = np.asarray(table.column("action").combine_chunks().flatten()).reshape(table.num_rows, -1).copy()
    row = int(np.flatnonzero(np.asarray(table.column("episode_index")) == 1)[2])
    actions[row, 0] = np.nan
    column = pa.FixedSizeListArray.from_arrays(pa.array(actions.reshape(-1), pa.float32()), actions.shape[1])
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column), path)
    return root


def test_nan_in_the_data_is_found_before_the_first_step_by_both_trainers(nan_in_data_only):
    """lerobot-train found it only when a batch sampled it (a traceback mid-run, progress bar last)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("test/ds", root=nan_in_data_only)
    assert np.isfinite(np.asarray(meta.stats["action"]["max"])).all()  # the stats do not show it
    with pytest.raises(ValueError, match=r"'action' has NaN/inf values in episodes \[1\]") as err:
        CQNASPolicy(CQNASConfig(**TINY, **FEATURES), dataset_meta=meta)  # what lerobot-train builds first
    assert "\n" not in str(err.value)
    with pytest.raises(
        DatasetValidationError, match=r"'action' has 1 NaN/inf values in 1 frames \(episodes \[1\]"
    ):
        load_dataset(DatasetConfig(repo_id="test/ds", root=str(nan_in_data_only), camera_keys=[]))


def test_lerobot_eval_names_the_missing_weights_file(tmp_path, monkeypatch):
    """lerobot-eval on a copied policy folder that lacks model.safetensors: LeRobot's raw FileNotFoundError
    from safetensors, after the envs were built."""
    from lerobot.scripts import lerobot_eval

    folder = tmp_path / "policy"
    CQNASPolicy(CQNASConfig(**TINY, **FEATURES)).save_pretrained(folder)
    (folder / "model.safetensors").unlink()
    argv = ["lerobot-eval", f"--policy.path={folder}", "--env.type=cqnas_metaworld", "--env.task=reach-v3",
            "--env.obs_type=state", "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={tmp_path / 'e'}"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(FileNotFoundError) as err:
        lerobot_eval.main()
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"policy folder {folder} lacks model.safetensors (the policy's weights")
    assert "copy the whole folder again" in message


def test_an_act_folder_with_policy_overrides_says_the_type(monkeypatch, capsys, tmp_path):
    """`--policy.path=<ACT folder> --policy.hidden_dim=32` said "unrecognized arguments: --hidden_dim=32"."""
    from lerobot.policies.act.configuration_act import ACTConfig

    act = tmp_path / "act"
    ACTConfig(device="cpu", push_to_hub=False).save_pretrained(act)
    code, out, err = run_main(monkeypatch, capsys, [f"--policy.path={act}", "--policy.hidden_dim=32"])
    assert code == 1
    assert last_line(err) == (
        f"cqnas-train: error: --policy.path={act} holds a 'act' policy: cqnas-train trains only "
        f"--policy.type=cqnas (its --policy.* options do not apply); point --policy.path at a CQN-AS policy "
        f"folder, or start anew with --policy.type=cqnas"
    )
    assert "unrecognized arguments" not in err
