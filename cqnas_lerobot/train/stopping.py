"""Stopping a run without losing it, or changing it.

A stop (Ctrl-C, SIGTERM from a scheduler, `kill`, a timeout) is taken at the run's next consistent point, the
top of an offline update or an online env step, where every update owed for the env steps taken is done and
every due evaluation and checkpoint is written: the state saved there is one an uninterrupted run passes
through, so `--resume=true` makes the same updates and env steps (the online episodes under way start again:
an env's simulator state is not in a checkpoint). A second signal stops at once (the checkpoint then holds
the state reached mid-step). An exception after work began also leaves a checkpoint
of the state reached. SIGKILL cannot be caught; checkpoint writes are atomic for it.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import signal
import threading

from tqdm import tqdm

from cqnas_lerobot.disk_errors import write_failure

log = logging.getLogger("cqnas-train")

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}  # the shell's 128 + signal number


class StopRequested(KeyboardInterrupt):
    """Raised at a consistent point after SIGINT / SIGTERM."""


class _Stop:
    signum: int | None = None  # the first stop signal received
    deferred: bool = False  # inside `stops_at_consistent_points`: the first signal waits for a stop point


_STOP = _Stop()


def stop_signal() -> int | None:
    return _STOP.signum


def stop_requested() -> bool:
    return _STOP.deferred and _STOP.signum is not None


def raise_stop() -> None:
    raise StopRequested(f"stopped by {signal.Signals(_STOP.signum or signal.SIGINT).name}")


def _on_signal(signum, _frame):
    if _STOP.deferred and _STOP.signum is None:
        _STOP.signum = signum
        log.warning(
            "%s: stopping at the end of this step (and its evaluation or checkpoint, if due), so that "
            "--resume=true goes on exactly; send it again to stop at once",
            signal.Signals(signum).name,
        )
        return
    _STOP.signum = _STOP.signum or signum
    raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


@contextlib.contextmanager
def handle_stop_signals():
    """SIGINT and SIGTERM raise KeyboardInterrupt (SIGTERM too, so it takes Ctrl-C's path) until
    `stops_at_consistent_points` defers them. A SIGINT that was ignored when the process started (a
    background job of a shell) stays ignored. Only the main thread can set handlers (elsewhere: unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STOP.signum, _STOP.deferred = None, False
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, _on_signal)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        _STOP.deferred = False


@contextlib.contextmanager
def stops_at_consistent_points():
    """Inside: the first stop signal is only recorded; the run raises StopRequested at its next stop point."""
    _STOP.deferred = True
    try:
        yield
    finally:
        _STOP.deferred = False


@contextlib.contextmanager
def children_ignore_ctrl_c():
    """Processes started inside (async env workers, through multiprocessing's forkserver, which starts once
    and passes its signal dispositions on) ignore SIGINT: a terminal's Ctrl-C reaches the whole process
    group, and a worker it stopped would break the step the main process is finishing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def close_progress_bars() -> None:
    """Close the bars of the phase a stop left, so none is drawn again after the stop line."""
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


def checkpoint_on_error(phase):
    """Wrap a Trainer phase: on any exception or stop, `self.save_after_error()`, then re-raise."""

    @functools.wraps(phase)
    def run_phase(self, *args, **kwargs):
        try:
            return phase(self, *args, **kwargs)
        except (Exception, KeyboardInterrupt) as exc:
            close_progress_bars()
            if write_failure(exc) is None:  # a full or read-only disk would refuse this save too
                self.save_after_error(exc)
            raise

    return run_phase


def stop_line(prog: str, trainer, exc: BaseException) -> tuple[str, int]:
    """The last line of a stopped run (what was saved, how to go on) and its exit code (130 / 143)."""
    from cqnas_lerobot.train.checkpoint import latest_checkpoint

    signum = _STOP.signum or signal.SIGINT
    name, code = signal.Signals(signum).name, EXIT_CODES.get(signum, 130)
    broke = "" if isinstance(exc, KeyboardInterrupt) else f" (and then: {type(exc).__name__}: {exc})"
    if trainer is None or trainer.log is None:
        return f"{prog}: stopped by {name} before training began{broke}: nothing to resume", code
    run_dir, s = trainer.run_dir, trainer.state
    again = f"{prog} --config_path={run_dir / 'train_config.json'} --resume=true"
    saved = trainer.stop_checkpoint
    at = f"at update {s.update}, env step {s.env_step}"
    if saved is not None:
        hard = isinstance(exc, KeyboardInterrupt) and not isinstance(exc, StopRequested)
        how = " at once (mid-step)" if hard else ""
        return f"{prog}: stopped by {name}{how} {at}{broke}: saved in {saved}; resume with: {again}", code
    newest = latest_checkpoint(run_dir)
    if newest is None:
        return (
            f"{prog}: stopped by {name} {at}{broke}, before any checkpoint: start again with: {again} "
            f"--allow_fresh_start=true",
            code,
        )
    return (
        f"{prog}: stopped by {name} {at}{broke}, not saved; the newest checkpoint is {newest}: "
        f"resume with: {again}",
        code,
    )
