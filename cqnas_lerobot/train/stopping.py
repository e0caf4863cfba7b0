"""Stopping a run without losing it: an exception, Ctrl-C or SIGTERM after work began leaves a checkpoint of
the state reached, and `--resume=true` continues from it (not from the last periodic one, or from nothing)."""

from __future__ import annotations

import functools
import signal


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


def interrupt_on_sigterm() -> None:
    """SIGTERM (a cluster scheduler's stop, `kill <pid>`, a timeout) raises KeyboardInterrupt in the main thread,
    so it takes Ctrl-C's path: checkpoint, then exit. SIGKILL cannot be caught; checkpoints are atomic for it."""

    def stop(signum, _frame):
        raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")

    signal.signal(signal.SIGTERM, stop)
