import logging
import os

# No hub on these machines: every test runs offline, and MuJoCo renders headless.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
# The suite's networks are tiny: one thread avoids OpenMP spin-waiting, which costs up to 10x on 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def fresh_logging():
    """The root logger as a new process finds it, for every test: a Trainer (LeRobot's init_logging) leaves a
    handler on its test's captured stderr, which is closed by the next test, and sets the level."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    root.handlers.clear()
    root.setLevel(logging.WARNING)
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
