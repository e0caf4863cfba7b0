"""A run's wall-clock is the sum over its launches (experiments/common/launch.run_counted), and a launch
killed outright (a session's end) still counts up to its last heartbeat: resumed runs report their cost."""

import multiprocessing
import os
import signal
import time

import pytest

from experiments.common import launch


def _launch_forever(log, walls):
    os.setpgid(0, 0)  # its own process group: the test kills it with its `sleep` child
    launch.WALL_HEARTBEAT_S = 0.2
    launch.run_counted("sleep", ["60"], log, False, walls)


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_a_killed_launch_still_counts_and_the_earlier_launches_are_kept(tmp_path):
    walls = tmp_path / "seed0.wall_s.txt"
    walls.write_text("5.0\n")  # an earlier launch of the same run
    child = multiprocessing.get_context("fork").Process(
        target=_launch_forever, args=(tmp_path / "a.log", walls)
    )
    child.start()
    time.sleep(2.0)
    os.killpg(child.pid, signal.SIGKILL)  # no `finally` runs: only the heartbeat has written
    child.join(timeout=30)
    lines = walls.read_text().split()
    assert lines[0] == "5.0" and len(lines) == 2
    assert 1.0 <= float(lines[1]) <= 2.5
    launch.run_counted("true", [], tmp_path / "b.log", False, walls)  # a launch that ends: one more line
    assert len(walls.read_text().split()) == 3 and launch.counted_wall(walls) >= 6.0
