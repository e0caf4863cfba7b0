"""Write into committed records the value of a setting whose default changed after they ran.

    .venv/bin/python experiments/record_defaults.py            # every JSON under results/ (in place)
    .venv/bin/python experiments/record_defaults.py --check    # list the records still lacking one, exit 1

A record carries its resolved config and its command, so that it reruns from a clone; a setting added later
takes its new default there. BEFORE names, per added setting, the behaviour the earlier code had (and which
records it applied to): the setting goes into the record's config beside its neighbour, and its flag onto the
cqnas-train command. No other field changes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.common.spec import ROOT
from experiments.relativize_records import record_files

# policy field -> (the value the earlier code behaved as, the field it follows in the config, which records)
BEFORE = {
    # the noise went on the critic's own sequence with a BC prior (on the executed action without one)
    "exploration_noise": (
        "critic_sequence",
        "exploration_std",
        lambda policy: bool(policy.get("bc_policy_path")),
    ),
}


def missing(record) -> list[str]:
    """The BEFORE settings a record (any JSON under results/) lacks."""
    policy = (record.get("config") or {}).get("policy") if isinstance(record, dict) else None
    if not isinstance(policy, dict):
        return []
    return [name for name, (_, _, applies) in BEFORE.items() if name not in policy and applies(policy)]


def rewrite(path: Path) -> bool:
    text = path.read_text()
    record = json.loads(text)
    names = missing(record)
    if not names:
        return False
    policy = record["config"]["policy"]
    for name in names:
        value, after, _ = BEFORE[name]
        items = list(policy.items())
        at = [k for k, _ in items].index(after) + 1 if after in policy else len(items)
        policy = dict(items[:at] + [(name, value)] + items[at:])
        if "cqnas-train" in record.get("command", ""):
            record["command"] += f" --policy.{name}={value}"
    record["config"]["policy"] = policy
    path.write_text(json.dumps(record, indent=2, default=str) + ("\n" if text.endswith("\n") else ""))
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--check", action="store_true", help="only list the records lacking a setting")
    args = parser.parse_args(argv)
    files = record_files(args.results)
    if args.check:
        lacking = [f for f in files if missing(json.loads(f.read_text()))]
        print("\n".join(str(f) for f in lacking))
        return 1 if lacking else 0
    changed = [f for f in files if rewrite(f)]
    print(f"{len(changed)} of {len(files)} records given the settings they ran with")
    return 0


if __name__ == "__main__":
    sys.exit(main())
