"""Stopping a run without losing it: an exception, Ctrl-C or SIGTERM after work began leaves a checkpoint of
the state reached, and `--resume=true` continues from it (not from the last periodic one, or from nothing)."""

from __future__ import annotations

import contextlib
import functools
import signal
import threading


def checkpoint_on_error(phase):
    """Wrap a Trainer phase: on any exception or KeyboardInterrupt, `self.save_after_error()`, then re-raise."""

    @functools.wraps(phase)
    def run_phase(self, *args, **kwargs):
        try:
            return phase(self, *args, **kwargs)
        except (Exception, KeyboardInterrupt):
            self.save_after_error()
            raise

    return run_phase


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Inside: SIGTERM (a cluster scheduler's stop, `kill <pid>`, a timeout) raises KeyboardInterrupt, so it
    takes Ctrl-C's path (checkpoint, then exit); the previous handler comes back after. Only the main thread
    can set handlers (elsewhere: unchanged). SIGKILL cannot be caught; checkpoint writes are atomic for it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, _frame):
        raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
