"""A write the disk refuses is recognised wherever it sits in the exception chain (issue 40), and a read-only or
full output folder is refused in one line when its lock file cannot be made: before any work."""

import errno

import pytest

from cqnas_lerobot import run_lock
from cqnas_lerobot.disk_errors import OutputWriteError, write_failure
from cqnas_lerobot.run_lock import FolderLock


class SafetensorError(Exception):
    """safetensors' Rust error: the OS's words only in its text."""


def test_refused_writes_are_recognised_in_the_chain():
    full = OSError(errno.ENOSPC, "No space left on device", "/runs/a/metrics.jsonl")
    assert write_failure(full) == ("no space left on device", "/runs/a/metrics.jsonl")
    assert write_failure(OSError(errno.EROFS, "Read-only file system"))[0] == "read-only file system"
    rust = SafetensorError(
        'Error while serializing: IoError(Os { code: 28, kind: StorageFull, message: "No space left on device" })'
    )
    assert write_failure(rust) == ("no space left on device", None)
    try:
        try:
            raise full
        except OSError as err:
            raise RuntimeError("saving failed") from err
    except RuntimeError as outer:
        assert write_failure(outer)[0] == "no space left on device"
    assert write_failure(ValueError("bad value")) is None
    assert write_failure(FileNotFoundError(errno.ENOENT, "No such file")) is None  # not the disk's refusal


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC])
def test_an_output_folder_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, code):
    def refused(path, *args, **kwargs):
        raise OSError(code, "refused", str(path))

    monkeypatch.setattr(run_lock, "open", refused, raising=False)
    out = tmp_path / "runs" / "ro"
    with pytest.raises(OutputWriteError) as info:
        FolderLock(out, "cqnas-train", "--output_dir").acquire()
    text = str(info.value)
    assert text.startswith(f"--output_dir={out} cannot be written (")
    assert ("make it writable" if code == errno.EROFS else "free space there") in text
    assert "choose another --output_dir" in text and "\n" not in text
    assert not (tmp_path / "runs").exists()  # the folders made for the lock are removed again
