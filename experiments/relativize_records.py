"""Rewrite committed records so that they hold paths relative to the repository root that made them.

    .venv/bin/python experiments/relativize_records.py            # every JSON under results/ (in place)
    .venv/bin/python experiments/relativize_records.py --check    # list the files still holding one, exit 1

Records written since experiments/common/files.py's write_record hold relative paths already; older ones
hold the absolute paths of the checkout that ran them (several checkouts, several machines). A checkout's root
is read from the paths themselves: the absolute prefix before its `outputs/`, `policies/` or `datasets_cfg/`
folder. Modules and folders that moved are named where they are now (MOVED: a record's command runs from a clone). Only
strings change (`<root>/outputs/x` -> `outputs/x`, `PYTHONPATH=<root>` -> `PYTHONPATH=.`, a moved module's
path); every number stays as it is, and a file is rewritten in the same layout (json indent 2).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from experiments.common.files import relative_paths
from experiments.common.spec import ROOT

MOVED = {  # the ACT baseline's LeRobot plugins, as module paths and as folders
    "experiments.lerobot_plugin": "experiments.baselines.act_state_env",
    "experiments/lerobot_plugin": "experiments/baselines/act_state_env",
    "experiments.lerobot_memory_columns": "experiments.baselines.memory_columns",
    "experiments/lerobot_memory_columns": "experiments/baselines/memory_columns",
    # the online-phase candidates: the pilot's folder also holds the chosen candidate's five seeds
    "results/campaign/proposals_pilot/": "results/campaign/proposals/",
    "outputs/experiments/proposals_pilot/": "outputs/experiments/proposals/",
}
_ROOT_OF = re.compile(r"(?<![\w./-])(/[^\s\"'=:;,]+?)/(?:outputs|policies|datasets_cfg)(?=/|[\s\"']|$)")
ABSOLUTE = re.compile(r"(?<![\w./-])/(?:work|home|tmp|root|mnt|scratch|data|Users)/")


def roots_in(text: str) -> set[str]:
    """The checkout roots a record's paths name."""
    return set(_ROOT_OF.findall(text)) | {str(ROOT)}


def record_files(results: Path):
    return sorted(Path(results).rglob("*.json"))


def rewrite(path: Path) -> bool:
    """Rewrite one file in place; True if it changed."""
    text = path.read_text()
    data = json.loads(text)
    new = moved_modules(relative_paths(data, roots=sorted(roots_in(text))))
    if new == data:
        return False
    _assert_same_numbers(data, new, path)
    out = json.dumps(new, indent=2, default=str) + ("\n" if text.endswith("\n") else "")
    path.write_text(out)
    return True


def moved_modules(value):
    """`value` with every MOVED path replaced by where it is now (inside longer strings too)."""
    if isinstance(value, str):
        for old, new in MOVED.items():
            value = value.replace(old, new)
        return value
    if isinstance(value, dict):
        return {k: moved_modules(v) for k, v in value.items()}
    if isinstance(value, list):
        return [moved_modules(v) for v in value]
    return value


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
    p.add_argument("--check", action="store_true", help="rewrite nothing: list files still to rewrite")
    args = p.parse_args(argv)
    if args.check:
        stale = lambda text: ABSOLUTE.search(text) or any(old in text for old in MOVED)  # noqa: E731
        left = [f for f in record_files(args.results) if stale(f.read_text())]
        print("\n".join(map(str, left)) or "no absolute paths, no moved module")
        return 1 if left else 0
    changed = [f for f in record_files(args.results) if rewrite(f)]
    print(f"{len(changed)} files rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
