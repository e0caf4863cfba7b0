"""A script's usual end once it has planned its runs: execute them, summarize, report, plot, print."""

from __future__ import annotations

from collections.abc import Callable

from experiments.common.report import plot_bars, write_report
from experiments.common.runs import execute
from experiments.common.spec import Run
from experiments.common.stats import summarize


def execute_and_report(
    args,
    runs: list[Run],
    name: str,
    title: str,
    plot_title: str,
    notes: str | Callable[[list[dict], list[dict]], str] = "",
) -> list[dict]:
    """Run the cells not done yet, summarize all of them (IQM per setting and method), write
    <out>/results.json and <out>/summary.md as experiments/<name>.py's report titled `title`, draw the rows'
    bars to <out>/<name>.png, print summary.md; the summary rows.

    notes: text under the table, or notes(results, rows) -> that text where it is drawn from the runs (it may
    add columns to the rows: results.json and the returned rows keep them)."""
    results = execute(args, runs)
    rows = summarize(results)
    if callable(notes):
        notes = notes(results, rows)
    write_report(args, name, f"{name}.py", title, results, rows, notes)
    plot_bars(rows, args.out / f"{name}.png", plot_title)
    print((args.out / "summary.md").read_text())
    return rows
