import os

# No hub on these machines: every test runs offline, and MuJoCo renders headless.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
# The suite's networks are tiny: one thread avoids OpenMP spin-waiting, which costs up to 10x on 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)
