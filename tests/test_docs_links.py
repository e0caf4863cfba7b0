"""Every relative link in the repository's markdown files points at a file or folder that exists.

Checks `[text](path)` and `![alt](path)` (and `[ref]: path` definitions) outside code blocks and inline code;
web links (any `scheme:`) and in-page anchors (`#...`) are skipped; for `path#anchor` only the path is checked.
"""

import os
import re
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Not the project's own documents: the venv, run outputs, caches, VCS metadata.
SKIP_DIRS = {".git", ".venv", "outputs", "node_modules", "__pycache__", ".pytest_cache", ".ruff_cache"}

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE_CODE = re.compile(r"(`+).*?\1")
# [text](target) / ![alt](target), target optionally in <...>, optionally followed by a "title".
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*(<[^>]*>|[^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")
REF_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)")
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def markdown_files() -> list[Path]:
    found = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info"))
        found += [Path(dirpath) / f for f in sorted(filenames) if f.lower().endswith(".md")]
    return found


def relative_links(text: str) -> list[tuple[int, str]]:
    """(line number, target) of every link that is neither a web link nor an in-page anchor."""
    links, in_fence = [], False
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        if in_fence:
            continue
        line = INLINE_CODE.sub("", line)
        targets = [m.group(1) for m in INLINE_LINK.finditer(line)]
        if m := REF_DEF.match(line):
            targets.append(m.group(1))
        for target in targets:
            target = target.strip("<>").strip()
            if not target or target.startswith("#") or SCHEME.match(target):
                continue
            links.append((number, target))
    return links


def resolve(md: Path, target: str) -> Path:
    path = unquote(target.split("#", 1)[0].split("?", 1)[0])
    return ROOT / path.lstrip("/") if path.startswith("/") else md.parent / path


def test_the_link_parser_finds_what_a_reader_sees():
    text = (
        'see [a](docs/a.md), ![img](fig.png "title") and [b](<dir with space/b.md#part>)\n'
        "`[not](code.md)` [web](https://x.org) [anchor](#here) [mail](mailto:a@b.c)\n"
        "```\n[in a block](block.md)\n```\n"
        "[ref]: ref/target.md\n"
    )
    assert [t for _, t in relative_links(text)] == [
        "docs/a.md",
        "fig.png",
        "dir with space/b.md#part",
        "ref/target.md",
    ]
    assert resolve(ROOT / "x" / "README.md", "../y.md#z") == ROOT / "x" / ".." / "y.md"


def test_the_markdown_files_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in markdown_files()}
    assert "README.md" in names
    assert not any(n.startswith((".venv/", "outputs/")) for n in names)


@pytest.mark.parametrize("md", markdown_files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(md: Path):
    broken = [
        f"{md.relative_to(ROOT)}:{line}: {target}"
        for line, target in relative_links(md.read_text(encoding="utf-8"))
        if not resolve(md, target).exists()
    ]
    assert not broken, "links to missing files:\n" + "\n".join(broken)
