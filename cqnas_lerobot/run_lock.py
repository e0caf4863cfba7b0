"""One writer per folder: a lock file that names its holder (process id, host, start time, command).

cqnas-train holds `<run>/.cqnas.lock` from its setup to its exit; cqnas-datagen holds `.<name>.cqnas.lock`
beside the dataset folder it writes (LeRobot creates that folder itself and refuses one that exists). Two
writers on one folder would interleave metrics.jsonl and leave whichever policy/ or checkpoint came last, so a
second one is refused in one line naming the holder.

The lock is an flock(2) on the file: the kernel releases it when the holder dies, kill -9 included, so a file
that is free but still names a holder is stale and is taken over with a line saying so (no guessing from
process ids, which the system reuses). On a filesystem without locks, the holder's process id is checked
instead (on this host only). A clean release deletes the file, so a finished folder holds no lock file.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import fcntl
import json
import os
import socket
import sys
from pathlib import Path

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.disk_errors import OutputWriteError, fix_for, write_failure

LOCK_NAME = ".cqnas.lock"
NO_LOCKS = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


class FolderBusyError(UserError):
    """Another live process writes the folder; the message names it."""


def lock_path(folder: Path, beside: bool) -> Path:
    folder = Path(folder)
    return folder.parent / f".{folder.name}{LOCK_NAME}" if beside else folder / LOCK_NAME


def _describe(holder: dict) -> str:
    text = holder.get("command") or ""
    command = f" ({text[:77]}...)" if len(text) > 80 else f" ({text})" if text else ""
    return (
        f"process {holder.get('pid', '?')} on {holder.get('host', '?')}, since {holder.get('started', '?')}"
        f"{command}"
    )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


class FolderLock:
    """`with FolderLock(folder, "cqnas-train", "--output_dir"):` holds the folder for this process.

    `beside=True` puts the lock file next to the folder (for a folder another library must create).
    """

    def __init__(self, folder: Path | str, prog: str, flag: str, beside: bool = False):
        self.folder, self.prog, self.flag, self.beside = Path(folder), prog, flag, beside
        self.path = lock_path(self.folder, beside)
        self._file = None
        self._created: list[Path] = []  # folders made for the lock, removed again if left empty

    @property
    def held(self) -> bool:
        return self._file is not None

    def acquire(self) -> FolderLock:
        """Hold the folder; a folder that cannot be written (read-only, full) is refused in one line here,
        before any work, since the lock file is the first thing written."""
        if self.held:
            return self
        try:
            return self._acquire()
        except OSError as err:
            if (failure := write_failure(err)) is None:
                raise
            reason = failure[0]
            raise OutputWriteError(
                f"{self.flag}={self.folder} cannot be written ({reason}: {failure[1] or self.path}): "
                f"{fix_for(reason)}, or choose another {self.flag}"
            ) from err

    def _acquire(self) -> FolderLock:
        self._make_parents()
        try:
            for _ in range(10):  # a holder that releases deletes the file: lock the new one then
                f = open(self.path, "a+")  # noqa: SIM115 - held open for the lifetime of the lock
                try:
                    flocked = self._flock(f)
                    if flocked and not self._same_file(f):
                        f.close()
                        continue
                    self._take(f, flocked)
                    return self
                except BaseException:
                    f.close()
                    raise
            raise FolderBusyError(f"{self.flag}={self.folder}: could not lock {self.path}: retry")
        except BaseException:
            self._remove_created()
            raise

    def release(self) -> None:
        if self._file is None:
            return
        try:
            if self._same_file(self._file):
                self.path.unlink(missing_ok=True)  # still holding it: a waiter then locks a new file
        finally:
            self._file.close()
            self._file = None
            self._remove_created()

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(
        self,
    ) -> None:  # a lock dropped unreleased (a trainer from `prepare` never run) frees the folder
        with contextlib.suppress(Exception):
            self.release()

    # ------------------------------------------------------------------------------------------- helpers
    def _make_parents(self) -> None:
        top = self.path.parent
        missing = [p for p in [top, *top.parents] if not p.exists()]
        top.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first

    def _remove_created(self) -> None:
        for folder in self._created:
            try:
                folder.rmdir()  # only when empty: whatever the run wrote stays
            except OSError:
                break
        self._created = []

    def _flock(self, f) -> bool:
        """True when locked; False on a filesystem without locks; FolderBusyError when held elsewhere."""
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            raise self._busy(self._read(f)) from None
        except OSError as e:
            if e.errno in NO_LOCKS:
                return False
            raise

    def _same_file(self, f) -> bool:
        try:
            return os.stat(self.path).st_ino == os.fstat(f.fileno()).st_ino
        except FileNotFoundError:
            return False

    @staticmethod
    def _read(f) -> dict:
        f.seek(0)
        try:
            holder = json.loads(f.read() or "{}")
        except ValueError:
            return {}
        return holder if isinstance(holder, dict) else {}

    def _busy(self, holder: dict) -> FolderBusyError:
        who = _describe(holder) if holder else "another process (starting up)"
        return FolderBusyError(
            f"{self.flag}={self.folder} is in use by {who}: two writers would mix their files; wait for it "
            f"to end, or choose another {self.flag} (lock file {self.path})"
        )

    def _take(self, f, flocked: bool) -> None:
        previous = self._read(f)
        me = os.getpid()
        if previous and not flocked:  # no kernel locks here: trust a live process id on this host only
            pid, host = previous.get("pid"), previous.get("host")
            if host != socket.gethostname() or (isinstance(pid, int) and pid != me and _alive(pid)):
                raise self._busy(previous)
        if previous and previous.get("pid") != me:
            print(
                f"{self.prog}: {self.flag}={self.folder} was locked by {_describe(previous)}, which ended "
                f"without releasing it (killed?): taking the lock over",
                file=sys.stderr,
                flush=True,
            )
        started = dt.datetime.now().astimezone().isoformat(timespec="seconds")
        command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])[:300] if sys.argv else ""
        f.seek(0)
        f.truncate()
        f.write(json.dumps({"pid": me, "host": socket.gethostname(), "started": started, "command": command}))
        f.flush()
        self._file = f


class NoLock:
    """What processes other than the main one of a multi-GPU launch hold (the main one locks)."""

    held = False

    def acquire(self) -> NoLock:
        return self

    def release(self) -> None:
        pass

    def __enter__(self) -> NoLock:
        return self

    def __exit__(self, *exc) -> None:
        pass
