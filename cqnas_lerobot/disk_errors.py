"""A write that the disk refuses (full, read-only, over quota) is the user's to fix, not a bug: it becomes one
line naming the folder, with how to go on, instead of a traceback.

The reason sits anywhere in the exception chain: an `OSError` with its errno (Python's own writes, numpy,
json), or only in the text of another exception (safetensors' `SafetensorError: ... IoError(Os { code: 28,
kind: StorageFull, message: "No space left on device" })`, written by Rust).
"""

from __future__ import annotations

import errno
from pathlib import Path

from cqnas_lerobot.cli_errors import UserError, exception_chain

REASONS = {
    errno.ENOSPC: "no space left on device",
    errno.EROFS: "read-only file system",
    errno.EDQUOT: "disk quota exceeded",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
}
TEXTS = {  # the OS's own words, as other libraries pass them on
    "no space left on device": errno.ENOSPC,
    "storagefull": errno.ENOSPC,
    "read-only file system": errno.EROFS,
    "readonlyfilesystem": errno.EROFS,
    "disk quota exceeded": errno.EDQUOT,
}


class OutputWriteError(UserError):
    """The disk refused a write of the run's (or dataset's) files; the message names the folder and the fix."""


def write_failure(exc: BaseException) -> tuple[str, str | None] | None:
    """(the reason, the file named, if any) when `exc` or an exception in its chain is a refused write;
    None otherwise (a bug, or an error of another kind)."""
    for e in exception_chain(exc):
        if isinstance(e, OSError) and e.errno in REASONS:
            name = e.filename if isinstance(e.filename, str | Path) else None
            return REASONS[e.errno], None if name is None else str(name)
    for e in exception_chain(exc):
        text = str(e).lower()
        for words, code in TEXTS.items():
            if words in text:
                return REASONS[code], None
    return None


def fix_for(reason: str) -> str:
    if reason == REASONS[errno.ENOSPC] or reason == REASONS[errno.EDQUOT]:
        return "free space there"
    return "make it writable"
