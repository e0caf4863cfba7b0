"""One writer per folder (issue 27 item 2): a second cqnas-train on a run folder, or cqnas-datagen on a dataset
folder, is refused in one line naming the holder; a lock left by a killed holder (kill -9) is taken over with
a line saying so; the run log's temporary files are private to their writer."""

import multiprocessing
import os
import signal
import socket
import sys
from pathlib import Path

import pytest

from cqnas_lerobot.datagen import cli as datagen
from cqnas_lerobot.run_lock import LOCK_NAME, FolderLock, lock_path
from cqnas_lerobot.train import cli
from cqnas_lerobot.train.run_log import plot_learning_curve

HOST = socket.gethostname()
# The other writer is a forked child that only locks a file and waits: fork's thread warning does not apply.
pytestmark = pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")


def run_main(monkeypatch, capsys, argv: list[str]) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *argv])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def last_line(text: str) -> str:
    return [line for line in text.splitlines() if line.strip()][-1]


def _hold(folder: str, beside: bool, ready) -> None:  # runs in a forked child: the other writer
    lock = FolderLock(folder, "cqnas-train", "--output_dir", beside=beside).acquire()
    ready.set()
    while lock.held:  # until killed
        signal.pause()


@pytest.fixture
def other_writer():
    """Start another process holding a folder's lock; it is killed with SIGKILL at the end (or earlier)."""
    context, children = multiprocessing.get_context("fork"), []

    def start(folder, beside: bool = False):
        ready = context.Event()
        child = context.Process(target=_hold, args=(str(folder), beside, ready), daemon=True)
        child.start()
        assert ready.wait(60), "the holder did not take the lock"
        children.append(child)
        return child

    yield start
    for child in children:
        if child.is_alive():
            os.kill(child.pid, signal.SIGKILL)
        child.join()


def train_args(run, dataset_root) -> list[str]:
    # a dataset that does not exist: whatever is refused first names itself (the lock comes before it)
    return ["--policy.type=cqnas", "--policy.push_to_hub=false", f"--dataset.root={dataset_root}",
            f"--output_dir={run}", "--resume=true"]  # fmt: skip


def test_a_second_writer_on_a_run_folder_is_refused_naming_the_holder(
    monkeypatch, capsys, tmp_path, other_writer
):
    """Two `--resume=true` on one run folder used to both run (or crash one on learning_curve.tmp.png)."""
    run = tmp_path / "run"
    holder = other_writer(run)
    code, out, err = run_main(monkeypatch, capsys, train_args(run, tmp_path / "no_such_dataset"))
    assert code == 1
    line = last_line(err)
    assert line.startswith(
        f"cqnas-train: error: --output_dir={run} is in use by process {holder.pid} on {HOST}"
    )
    assert "wait for it to end, or choose another --output_dir" in line
    assert "Traceback" not in err and "run folder" not in out  # refused before any work
    assert sorted(p.name for p in run.iterdir()) == [LOCK_NAME]  # the holder's lock, untouched
    assert f'"pid": {holder.pid}' in (run / LOCK_NAME).read_text()


def test_a_killed_writers_lock_is_taken_over_with_a_line(monkeypatch, capsys, tmp_path, other_writer):
    run = tmp_path / "run"
    holder = other_writer(run)
    os.kill(holder.pid, signal.SIGKILL)  # no chance to release: the file still names it
    holder.join()
    assert (run / LOCK_NAME).is_file()
    code, out, err = run_main(monkeypatch, capsys, train_args(run, tmp_path / "no_such_dataset"))
    assert code == 1
    takeover = next(x for x in err.splitlines() if "taking the lock over" in x)
    assert takeover.startswith(
        f"cqnas-train: --output_dir={run} was locked by process {holder.pid} on {HOST}"
    )
    assert takeover.endswith("which ended without releasing it (killed?): taking the lock over")
    assert "--resume=true but" in last_line(err)  # then the next check speaks
    assert not (run / LOCK_NAME).exists()  # released on the way out


def test_a_refused_setup_leaves_no_folder_and_a_finished_one_no_lock(tmp_path):
    folder = tmp_path / "a" / "run"
    with FolderLock(folder, "cqnas-train", "--output_dir") as lock:
        assert lock.held and (folder / LOCK_NAME).is_file()
        with pytest.raises(RuntimeError, match=rf"in use by process {os.getpid()} on {HOST}"):
            FolderLock(folder, "cqnas-train", "--output_dir").acquire()  # a second writer, this process
    assert not (tmp_path / "a").exists()  # made for the lock, empty again: removed
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("{}\n")
    with FolderLock(folder, "cqnas-train", "--output_dir"):
        pass
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.jsonl"]


def test_a_second_datagen_on_a_dataset_folder_is_refused(capsys, tmp_path, other_writer):
    root = tmp_path / "datasets" / "reach"
    holder = other_writer(root, beside=True)
    args = ["--task=reach-v3", "--obs_type=state", "--num_episodes=1", "--max_episode_steps=5",
            f"--dataset.root={root}", "--dataset.repo_id=local/reach"]  # fmt: skip
    code = datagen.main(args)
    err = capsys.readouterr().err
    assert code == 1
    assert last_line(err).startswith(
        f"cqnas-datagen: error: --dataset.root={root} is in use by process {holder.pid} on {HOST}"
    )
    assert not root.exists()  # LeRobot never started writing it
    assert lock_path(root, beside=True).is_file()


def _plot_repeatedly(path: str, errors) -> None:  # a forked child: one more writer of the curve
    history = [
        {"phase": "offline", "update": 10 * i, "env_step": 0, "success_rate": 0.1 * i} for i in range(5)
    ]
    try:
        for _ in range(15):
            plot_learning_curve(history, Path(path))
        errors.put("")
    except Exception as e:  # noqa: BLE001 - reported to the test
        errors.put(repr(e))


def test_learning_curve_writers_do_not_share_a_temporary_file(tmp_path):
    """Two processes writing learning_curve.png (two resumed runs, before the lock) renamed each other's
    learning_curve.tmp.png away: FileNotFoundError."""
    context = multiprocessing.get_context("fork")
    errors = context.Queue()
    writers = [context.Process(target=_plot_repeatedly, args=(str(tmp_path / "learning_curve.png"), errors))
               for _ in range(3)]  # fmt: skip
    for w in writers:
        w.start()
    for w in writers:
        w.join()
    assert [errors.get() for _ in writers] == ["", "", ""]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["learning_curve.png"]  # no temporary left
