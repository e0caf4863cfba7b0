"""Atomic writes: a stopped script never leaves a half-written result. Records hold paths relative to the
repository root (`relative_paths`), so a record means the same on a clone; `resolve` reads them back."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from experiments.common.spec import ROOT


def write_json(path: Path, data) -> None:
    write_text(path, json.dumps(data, indent=2, default=str))


def write_record(path: Path, record) -> None:
    """A run record (or a file of them): its paths under the repository root written relative to it."""
    write_json(path, relative_paths(record))


def write_text(path: Path, text: str) -> None:
    """Atomic: write a temporary file, then os.replace. The temporary name carries the process id: parallel
    launches of one experiment write its summary.md and results.json at the same moment."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _root_pattern(roots) -> re.Pattern:
    """A root as a whole path: followed by '/' (dropped with it) or by the end of a token ('.' in its place);
    not a prefix of a longer name (/work/tree is not a root of /work/tree2)."""
    alternatives = "|".join(re.escape(str(r).rstrip("/")) for r in sorted(roots, key=lambda r: -len(str(r))))
    return re.compile(rf"(?<![\w./-])(?:{alternatives})(/|(?=[\s:;'\"=,)\]}}]|$))")


def _dedupe_pythonpath(text: str) -> str:
    """PYTHONPATH=.:. (two roots that became the same) -> PYTHONPATH=."""

    def one(m: re.Match) -> str:
        return "PYTHONPATH=" + ":".join(dict.fromkeys(m.group(1).split(":")))

    return re.sub(r"PYTHONPATH=([^\s'\"]+)", one, text)


def relative_paths(value, roots=(ROOT,)):
    """`value` (a record: dicts, lists, strings) with every path under one of `roots` made relative to it
    (`<root>/outputs/x` -> `outputs/x`, `<root>` -> `.`), inside longer strings too (commands, flags). Paths
    elsewhere (a --out outside the checkout) stay as they are; numbers are untouched."""
    pattern = _root_pattern(roots)

    def walk(v):
        if isinstance(v, str):
            out = pattern.sub(lambda m: "" if m.group(1) == "/" else ".", v)
            return _dedupe_pythonpath(out) if out != v else v
        if isinstance(v, dict):
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        if isinstance(v, Path):
            return walk(str(v))
        return v

    return walk(value)


def resolve(path) -> Path:
    """A path read from a record: relative ones are relative to the repository root."""
    path = Path(path)
    return path if path.is_absolute() else ROOT / path
