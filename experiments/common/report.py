"""What a script writes at the end: results.json, summary.md, and bar plots."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from experiments.common.cli import script_command
from experiments.common.files import write_record, write_text
from experiments.common.spec import EVAL_SEED, ROOT


def fmt(x, digits=2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def markdown_table(rows: list[dict], setting_title: str = "setting") -> str:
    lines = [
        f"| {setting_title} | method | n seeds (runs) | IQM final success [95% CI] | IQM offline success "
        "| wall-clock per run (s) | updates/s (offline) | env steps/s (online) | command |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(
            f"| {r['setting']} | {r['label']} | {r['n_seeds']} ({r['n_runs']}) | {fmt(r['iqm_final'])} "
            f"[{fmt(r['final_ci'][0])}, {fmt(r['final_ci'][1])}] | {fmt(r['iqm_offline'])} | "
            f"{fmt(r['wall_s_per_run'], 0)} | {fmt(r['updates_per_s'], 1)} | "
            f"{fmt(r['online_env_steps_per_s'], 1)} | [{i}](#commands) |"
        )
    return "\n".join(lines)


def write_report(args, name: str, script: str, title: str, results: list[dict], rows: list[dict],
                 notes: str = "", tables: str | None = None, extra: dict | None = None) -> None:  # fmt: skip
    """<out>/results.json (raw per-seed runs + summary rows) and <out>/summary.md."""
    command = script_command(script, args.argv)
    arguments = {k: v for k, v in vars(args).items() if k != "argv" and not k.startswith("_")}
    write_record(args.out / "results.json", {
        "experiment": name, "command": command, "args": arguments, "runs": results, "summary": rows,
        **(extra or {}),
    })  # fmt: skip
    launch = "in-process (no interpreter start-up)" if args.inprocess else "subprocess per run"
    md = [
        f"# {title}",
        "",
        f"Command: `{command}`",
        "",
        f"Budget per run: {args.offline_steps} offline updates, {args.online_steps} online env steps, "
        f"{args.eval_episodes} evaluation episodes (held-out seeds from {EVAL_SEED}); seeds "
        f"{args.seed_list}; tasks {args.tasks}; datasets of {args.dataset_episodes} episodes; overrides "
        f"{args.set_dict or 'none'}; launcher: {launch}. IQM over all task x seed runs, 95% stratified "
        "bootstrap CI (seeds resampled within tasks; exact, all n^n resamples, for <= 5 seeds of one task, else 10000 resamples). Wall-clock: the whole run (start-up, "
        "training, evaluations); updates/s: the offline phase's average from the run's metrics.jsonl.",
        "",
        tables if tables is not None else markdown_table(rows),
        "",
    ]
    if notes:
        md += [notes, ""]
    failed = sorted(Path(args.out).glob("runs/**/*.failed.txt"))
    if failed:
        md += [f"**{len(failed)} run(s) failed** (rerun the command to retry them):", ""]
        md += [f"- `{f}`: {f.read_text().strip().splitlines()[0][:300]}" for f in failed] + [""]
    md += [
        "## Commands",
        "",
        "The first run of each row (the others differ in --seed, --env.task, dataset):",
        "",
    ]
    for i, r in enumerate(rows, 1):
        md.append(f"{i}. `{r['command']}`")
    md += ["", f"Raw per-seed results: `{args.out / 'results.json'}`; plot: `{args.out / (name + '.png')}`."]
    write_text(args.out / "summary.md", "\n".join(md) + "\n")


def plot_bars(rows: list[dict], path: Path, title: str, group_key: str = "setting", ylabel="success rate"):
    """Grouped bars of IQM final success with 95% CI whiskers (offline IQM as a black diamond)."""
    groups = list(dict.fromkeys(r[group_key] for r in rows))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    width = 0.8 / max(1, len(labels))
    fig_width = max(5.0, 1.2 + 1.6 * len(groups) * max(1, len(labels)) * 0.5)
    with figure(path, size=(fig_width, 3.6)) as (_, [ax]):
        for j, label in enumerate(labels):
            xs, ys, lo, hi, off = [], [], [], [], []
            for g_i, g in enumerate(groups):
                r = next((r for r in rows if r[group_key] == g and r["label"] == label), None)
                if r is None:
                    continue
                xs.append(g_i - 0.4 + width * (j + 0.5))
                ys.append(np.nan_to_num(r["iqm_final"]))
                lo.append(max(0.0, ys[-1] - np.nan_to_num(r["final_ci"][0], nan=ys[-1])))
                hi.append(max(0.0, np.nan_to_num(r["final_ci"][1], nan=ys[-1]) - ys[-1]))
                off.append(r["iqm_offline"])
            ax.bar(xs, ys, width * 0.9, yerr=[lo, hi], capsize=3, label=label, ecolor="0.3")
            off = [np.nan if o is None else o for o in off]
            ax.scatter(
                xs, off, marker="D", s=16, color="black", zorder=3, label="offline IQM" if j == 0 else None
            )
        ax.set_xticks(range(len(groups)), groups)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"IQM {ylabel}")
        ax.set_title(title + "  (bars: final IQM, 95% CI)", fontsize=9)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))


@contextlib.contextmanager
def figure(path: Path, ncols: int = 1, size=(5.0, 3.6)):
    """A matplotlib figure saved atomically to path on exit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(size[0] * ncols, size[1]), squeeze=False)
    yield fig, list(axes[0])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def write_up_main(
    report: Callable[[Path], list[str]], out: str, doc: str, argv: list[str] | None = None
) -> list[str]:
    """The command line of a write-up generated from committed records: `--results` (the folder holding the
    records), `--out` (the markdown it writes, `out` relative to the repository by default); printed too."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", type=Path, default=ROOT / "results", help="the folder holding campaign*/")
    p.add_argument("--out", type=Path, default=ROOT / out)
    args = p.parse_args(argv)
    lines = report(args.results)
    write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return lines
