"""cqnas-datagen on a disk that fills up (simulated: the write after the first episode raises ENOSPC): one line
naming --dataset.root, exit code 1, and the same command then continues; meta/info.json keeps LeRobot's file
sizes (100 / 200 MB) whether the dataset was interrupted or resumed, not the writer's 1e-09 (issue 40)."""

import errno
import json

from cqnas_lerobot.datagen import cli as datagen
from cqnas_lerobot.datagen import resume

ARGS = ["--task=reach-v3", "--noise=noisy", "--obs_type=state", "--max_episode_steps=30", "--seed=3",
        "--num_episodes=3", "--dataset.repo_id=local/disk"]  # fmt: skip


def file_sizes(root) -> tuple:
    info = json.loads((root / "meta" / "info.json").read_text())
    return info["data_files_size_in_mb"], info["video_files_size_in_mb"]


def test_a_full_disk_is_one_line_and_the_rerun_continues(tmp_path, monkeypatch, capsys):
    root = tmp_path / "ds"
    real, calls = resume.write_progress, []

    def full_after_one_episode(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(
                errno.ENOSPC, "No space left on device", str(root / "meta" / "cqnas_datagen_progress.json")
            )
        return real(*args, **kwargs)

    monkeypatch.setattr(resume, "write_progress", full_after_one_episode)
    assert datagen.main([*ARGS, f"--dataset.root={root}"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith(
        f"cqnas-datagen: error: could not write --dataset.root={root} (no space left on device"
    )
    assert "free space there, then rerun the same command: it continues from the 1 complete episodes" in line
    assert file_sizes(root) == (100, 200)  # an interrupted dataset reads like a finished one
    monkeypatch.undo()

    assert datagen.main([*ARGS, f"--dataset.root={root}"]) == 0
    out = capsys.readouterr().out
    assert f"continuing {root}: 1 of 3 episodes complete" in out
    progress = json.loads((root / "meta" / "cqnas_datagen_progress.json").read_text())
    assert progress["complete"] and len(progress["episodes"]) == 3
    assert file_sizes(root) == (100, 200)  # resumed: not 1e-09
