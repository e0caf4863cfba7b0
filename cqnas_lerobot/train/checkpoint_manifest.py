"""A checkpoint's manifest.json: every file's size and sha256, written last, so a folder is a complete
checkpoint only when its manifest is there and every file still matches it (a truncated or changed file, or
a copy cut short, is found before anything is loaded from it)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

MANIFEST_FILE = "manifest.json"
FORMAT = "cqnas-checkpoint-2"

# folder -> (files' sizes and mtimes, reason): a checkpoint verified once in a process is not hashed again
# (the budget check before the run and the restore read the same one) unless a file changed since.
_verified: dict[Path, tuple[tuple, str | None]] = {}


def _sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_manifest(folder: Path, exclude: set[str] = frozenset()) -> None:
    """Hash every file under `folder` (but `exclude`'s, relative names) into its manifest.json: call it after
    the last file is written."""
    folder = Path(folder)
    files = {
        p.relative_to(folder).as_posix(): {"size": p.stat().st_size, "sha256": _sha256(p)}
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != MANIFEST_FILE and p.relative_to(folder).as_posix() not in exclude
    }
    tmp = folder / f".{MANIFEST_FILE}.tmp"
    tmp.write_text(json.dumps({"format": FORMAT, "files": files}, indent=1))
    tmp.replace(folder / MANIFEST_FILE)


def _listed_files(folder: Path) -> dict:
    manifest = json.loads((folder / MANIFEST_FILE).read_text())
    if manifest.get("format") != FORMAT:
        raise ValueError(f"format {manifest.get('format')!r}, expected {FORMAT!r}")
    return manifest["files"]


def damage(folder: Path) -> str | None:
    """Why `folder` is not a complete checkpoint (a short reason naming the file), or None if it is."""
    folder = Path(folder)
    if not (folder / MANIFEST_FILE).is_file():
        return f"no {MANIFEST_FILE} (its writing was cut short)"
    try:
        files = _listed_files(folder)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{MANIFEST_FILE} unreadable ({exc})"
    stats = []
    for name, entry in files.items():
        path = folder / name
        if not path.is_file():
            return f"{name} is missing"
        size = path.stat().st_size
        if size != entry["size"]:
            return f"{name} is {size} bytes, its manifest says {entry['size']}"
        stats.append((name, size, path.stat().st_mtime_ns))
    key = tuple(stats)
    cached = _verified.get(folder.resolve())
    if cached is not None and cached[0] == key:
        return cached[1]
    changed = (name for name, entry in files.items() if _sha256(folder / name) != entry["sha256"])
    reason = next((f"{name} differs from its manifest's sha256" for name in changed), None)
    _verified[folder.resolve()] = (key, reason)
    return reason
