"""Rewrite committed records so that they hold paths relative to the repository root that made them.

    .venv/bin/python experiments/relativize_records.py            # every JSON under results/ (in place)
    .venv/bin/python experiments/relativize_records.py --check    # list the files still holding one, exit 1

Records written since experiments/common/files.py's write_record hold relative paths already; older ones
hold the absolute paths of the checkout that ran them (several checkouts, several machines). A checkout's root
is read from the paths themselves: the absolute prefix before its `outputs/`, `policies/` or `datasets_cfg/`
folder. Only strings change (`<root>/outputs/x` -> `outputs/x`, `PYTHONPATH=<root>` -> `PYTHONPATH=.`); every
number stays as it is, and a file is rewritten in the same layout (json indent 2). results/campaign/
proposals_pilot/ is left out: a running experiment writes into it.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from experiments.common.files import relative_paths
from experiments.common.spec import ROOT

SKIP = ("campaign/proposals_pilot",)
_ROOT_OF = re.compile(r"(?<![\w./-])(/[^\s\"'=:;,]+?)/(?:outputs|policies|datasets_cfg)(?=/|[\s\"']|$)")
ABSOLUTE = re.compile(r"(?<![\w./-])/(?:work|home|tmp|root|mnt|scratch|data|Users)/")


def roots_in(text: str) -> set[str]:
    """The checkout roots a record's paths name."""
    return set(_ROOT_OF.findall(text)) | {str(ROOT)}


def record_files(results: Path):
    for path in sorted(Path(results).rglob("*.json")):
        if not any(part in path.as_posix() for part in SKIP):
            yield path


def rewrite(path: Path) -> bool:
    """Rewrite one file in place; True if it changed."""
    text = path.read_text()
    data = json.loads(text)
    new = relative_paths(data, roots=sorted(roots_in(text)))
    if new == data:
        return False
    _assert_same_numbers(data, new, path)
    out = json.dumps(new, indent=2, default=str) + ("\n" if text.endswith("\n") else "")
    path.write_text(out)
    return True


def _assert_same_numbers(a, b, where) -> None:
    if isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _assert_same_numbers(a[k], b[k], where)
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for x, y in zip(a, b):
            _assert_same_numbers(x, y, where)
    elif not isinstance(a, str):
        assert type(a) is type(b) and (a == b or a != a and b != b), where  # NaN: the same NaN


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", type=Path, default=ROOT / "results")
    p.add_argument("--check", action="store_true", help="rewrite nothing: list files with absolute paths")
    args = p.parse_args(argv)
    if args.check:
        left = [f for f in record_files(args.results) if ABSOLUTE.search(f.read_text())]
        print("\n".join(map(str, left)) or "no absolute paths")
        return 1 if left else 0
    changed = [f for f in record_files(args.results) if rewrite(f)]
    print(f"{len(changed)} files rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
