"""Running the console tools (cqnas-datagen, cqnas-train, lerobot-train, lerobot-eval): subprocess or in-process."""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from experiments.common.files import write_text
from experiments.common.spec import ROOT

ENTRY_POINTS = {  # console script -> module with main()
    "cqnas-datagen": "cqnas_lerobot.datagen.cli",
    "cqnas-train": "cqnas_lerobot.train.cli",
    "lerobot-train": "lerobot.scripts.lerobot_train",
    "lerobot-eval": "lerobot.scripts.lerobot_eval",
}


def stop_on_sigterm() -> None:
    """SIGTERM -> SystemExit, so `finally` blocks stop the child and no tmp file is left as a result."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))


def run_tool(tool: str, args: list[str], log_path: Path, inprocess: bool, env: dict | None = None) -> float:
    """Run a console script (subprocess, output to log_path) or its main() in this process; wall seconds.

    env is for the subprocess (act.py's PYTHONPATH: this checkout's plugins); this process needs none of it,
    having imported the experiments package already."""
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if inprocess:
        _run_inprocess(tool, args)
        return time.perf_counter() - t0
    exe = Path(sys.executable).parent / tool
    cmd = [str(exe) if exe.exists() else tool, *args]
    full_env = {**os.environ, **(env or {})}
    with open(log_path, "w") as log:
        log.write(shlex.join([tool, *args]) + "\n\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=full_env, cwd=ROOT)
        try:
            rc = proc.wait()
        finally:
            if proc.poll() is None:  # interrupted: stop the child too
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
    if rc != 0:
        tail = "".join(log_path.read_text().splitlines(keepends=True)[-25:])
        raise RuntimeError(f"{tool} failed (exit {rc}); log {log_path}:\n{tail}")
    return time.perf_counter() - t0


WALL_HEARTBEAT_S = 60.0  # how often a running launch's seconds so far are written


def run_counted(tool: str, args: list[str], log_path: Path, inprocess: bool, walls: Path, env=None) -> None:
    """run_tool, its wall seconds a line of `walls`: a run resumed over several launches costs the sum. The
    line is rewritten every WALL_HEARTBEAT_S while it runs, so a launch killed outright (a session's end,
    SIGKILL) still counts up to its last heartbeat."""
    walls.parent.mkdir(parents=True, exist_ok=True)
    earlier = walls.read_text() if walls.exists() else ""
    t0 = time.perf_counter()

    def write_elapsed():
        write_text(walls, f"{earlier}{time.perf_counter() - t0:.1f}\n")

    def heartbeat():
        while not stop.wait(WALL_HEARTBEAT_S):
            write_elapsed()

    stop = threading.Event()
    beat = threading.Thread(target=heartbeat, daemon=True)
    beat.start()
    try:
        run_tool(tool, args, log_path, inprocess, env=env)
    finally:
        stop.set()
        beat.join()
        write_elapsed()


def counted_wall(walls: Path) -> float | None:
    """The seconds run_counted wrote to `walls`, summed over the launches; None if it never ran here."""
    return sum(map(float, walls.read_text().split())) if walls.exists() else None


def _run_inprocess(tool: str, args: list[str]) -> None:
    import importlib

    module = importlib.import_module(ENTRY_POINTS[tool])
    saved_argv, saved_cwd = sys.argv, os.getcwd()
    sys.argv = [tool, *args]
    try:
        os.chdir(ROOT)
        if tool == "cqnas-datagen":
            rc = module.main(args)
        else:
            rc = module.main()
    except SystemExit as e:  # argument errors exit
        rc = e.code
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
    if rc not in (None, 0):
        raise RuntimeError(f"{tool} {shlex.join(args)} failed (exit {rc})")
