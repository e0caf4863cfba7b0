"""Headless MuJoCo rendering on a CPU machine: pick a GL backend, and make rendering cheap.

MUJOCO_GL must be decided before `mujoco` is first imported (it picks its GL context class at import),
so `cqnas_lerobot.envs` calls `select_gl_backend()` before importing metaworld.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

GL_BACKENDS = ("egl", "osmesa")
DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"

_PROBE = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"


def _backend_works(backend: str) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
    except subprocess.TimeoutExpired:
        return False
    return result.returncode == 0


@functools.cache
def select_gl_backend() -> str:
    """Keep a user's MUJOCO_GL; otherwise probe EGL, then OSMesa (each in a throwaway process).

    The choice goes into os.environ so that subprocesses (AsyncVectorEnv workers) inherit it.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if not chosen:
        chosen = next((b for b in GL_BACKENDS if _backend_works(b)), "")
        if not chosen:
            raise RuntimeError(
                f"No headless MuJoCo GL backend works (tried {', '.join(GL_BACKENDS)}): "
                f"install the Debian packages `{DEBIAN_PACKAGES}` (make setup does) or set MUJOCO_GL."
            )
        os.environ["MUJOCO_GL"] = chosen
    if chosen in GL_BACKENDS:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen


def make_rendering_cheap(model) -> None:
    """Shadows dominate the CPU render cost (12-15 fps -> 140-160 fps at 84x84, ../shared/docs/sim_notes.md).

    Must run before the first renderer is created: offscreen multisampling is read when the context is made.
    """
    model.light_castshadow[:] = 0
    model.mat_reflectance[:] = 0
    model.vis.quality.offsamples = 0
