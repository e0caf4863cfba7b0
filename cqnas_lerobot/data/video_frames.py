"""Dataset video into the in-memory uint8 frame cache: one front-to-back decode per file, frames resized to the
configured size, and the memory that cache will take (checked before decoding)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cqnas_lerobot.data.dataset_config import DatasetValidationError


def estimate_cache_bytes(num_frames: int, image_shapes: dict[str, tuple[int, int, int]]) -> int:
    """Bytes of the uint8 frame cache: every frame stored once per camera."""
    return int(sum(num_frames * int(np.prod(s)) for s in image_shapes.values()))


def available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def resize_frame(frame_hwc: np.ndarray, hw: tuple[int, int] | None) -> np.ndarray:
    """An HWC frame at (h, w): area-averaged down, linear up (the dataset cache and the online frames alike)."""
    if hw is None or frame_hwc.shape[:2] == hw:
        return frame_hwc
    import cv2

    h, w = hw
    interp = cv2.INTER_AREA if h < frame_hwc.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(frame_hwc, (w, h), interpolation=interp)


def decode_video_into(
    out: np.ndarray,
    video_path: Path,
    query_ts: np.ndarray,
    rows: np.ndarray,
    tolerance_s: float,
    hw: tuple[int, int] | None,
) -> None:
    """Decode `video_path` once, front to back, writing the frame nearest each query timestamp (within
    tolerance) to out[rows] as CHW uint8."""
    import av

    order = np.argsort(query_ts, kind="stable")
    query_ts, rows = query_ts[order], rows[order]
    filled = np.zeros(len(rows), bool)
    last = query_ts[-1] + tolerance_s
    with av.open(str(video_path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        container.seek(
            max(round(query_ts[0] / stream.time_base) - 1, 0), backward=True, any_frame=False, stream=stream
        )
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            ts = float(frame.pts * stream.time_base)
            lo = np.searchsorted(query_ts, ts - tolerance_s, "left")
            hi = np.searchsorted(query_ts, ts + tolerance_s, "right")
            if hi > lo:
                img = resize_frame(frame.to_ndarray(format="rgb24"), hw).transpose(2, 0, 1)
                out[rows[lo:hi]] = img
                filled[lo:hi] = True
            if ts > last:
                break
    if not filled.all():
        missing = query_ts[~filled]
        raise DatasetValidationError(
            f"{video_path}: {len(missing)} frames have no decoded video frame within {tolerance_s}s "
            f"(first missing timestamp {missing[0]:.4f}s): the video and the parquet timestamps disagree; "
            f"re-encode the video or raise LeRobotDataset's tolerance"
        )
