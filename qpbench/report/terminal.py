"""What the terminal shows.

Progress bars, the comparison table (80 columns), the warnings a user must read, and
``qpbench diff``'s table (:func:`diff_table`, 80 columns too).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from qpbench.report import tables
from qpbench.report.diff import CRASHED, IMPROVED, ONE_SIDED, REGRESSED, Diff, Line
from qpbench.report.diff_files import cell, shown, summary_line
from qpbench.sim.safety import warning_label, warnings_of


console = Console(stderr=True, soft_wrap=True)  # messages are lines: never wrapped


out_console = Console(width=None if sys.stdout.isatty() else 200)


def progress_bar() -> Progress:
    """The progress bar used by every long command."""
    return Progress(
        TextColumn("{task.description:<28}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def stop(bar: Progress) -> None:
    """Stop ``bar`` if it was started (stopping one that never started prints an empty line)."""
    if bar.live.is_started:
        bar.stop()


def comparison_progress(bar: Progress, parallel: bool) -> Callable[[str, float, int, int], None]:
    """A :data:`qpbench.experiments.compare.ProgressCallback` drawing on ``bar``.

    A row per run, or one row for a pool.
    """
    rows: dict[str, TaskID] = {}

    def update(label: str, fraction: float, done: int, total: int) -> None:
        bar.start()
        if parallel:
            if "pool" not in rows:
                rows["pool"] = bar.add_task(f"{total} runs in parallel", total=total)
            bar.update(rows["pool"], completed=done, description=f"{label} done")
            return
        if label not in rows:
            rows[label] = bar.add_task(label, total=1.0)
        bar.update(rows[label], completed=fraction)

    return update


def show_folder(
    out: Path, summaries: list[dict[str, Any]], title: str, left_out: list[str]
) -> None:
    """Print the table of a rendered result folder, its warnings, and what was left out."""
    out_console.print(comparison_table(summaries, title))
    print_warnings(summaries)
    if left_out:
        console.print(
            "[yellow]left out of the summary, recorded with another configuration than "
            f"{out}/config.json: {', '.join(left_out)} (redo them, or choose another "
            "--out)[/yellow]"
        )
    console.print(
        f"results in {out}/ (full table: {out / 'summary.md'}, report: {out / 'report.html'})"
    )


def comparison_table(summaries: list[dict[str, Any]], title: str) -> Table:
    """The terminal's comparison table, readable at 80 columns.

    Its columns: :data:`qpbench.report.tables.TERMINAL_COLUMNS`.
    """
    notes = "\n".join(tables.terminal_notes(summaries)) or None
    table = Table(
        title=title, caption=notes, box=None, pad_edge=False, header_style="bold"
    )  # 2 spaces apart
    for index, (header, _) in enumerate(tables.TERMINAL_COLUMNS):
        table.add_column(
            Text(header), justify="left" if index == 0 else "right", no_wrap=True
        )  # Text: "[mm]" is no markup
    for row, summary in zip(tables.terminal_rows(summaries), summaries):
        bad = summary.get("error") or summary.get("failures") or summary.get("safe") is False
        table.add_row(*map(Text, row), style="red" if bad else None)
    return table


def print_warnings(summaries: list[dict[str, Any]]) -> None:
    """One line per run that crashed, and per breach (:func:`qpbench.sim.safety.warnings_of`): a red
    ``warning: BACKEND UNSAFE: ...`` where it makes the run unsafe, a yellow
    ``warning: BACKEND: ...`` where it does not."""
    for summary in summaries:
        if summary.get("error"):
            console.print(f"[red]{summary['backend']}: run crashed: {summary['error']}[/red]")
        for notice in warnings_of(summary):
            label = warning_label(summary["backend"], notice)
            console.print(
                Text(f"warning: {label}: {notice.text}", style="red" if notice.unsafe else "yellow")
            )


#: Widths of the diff's columns: metric, old, new, change, limit (the verdict last): 79 columns.
DIFF_WIDTHS = (20, 11, 11, 11, 9)


def diff_table(result: Diff, every: bool = False) -> Text:
    """The terminal's table of a :class:`~qpbench.report.diff.Diff`, at most 80 columns wide.

    A row's label on a line of its own (however long), then its metrics that changed
    (``every``: all) in fixed columns, regressions in red and improvements in green; the rows
    of one folder only are :func:`show_diff`'s one line.
    """
    text = Text(_diff_line(("metric", "old", "new", "change", "limit", "verdict")), style="bold")
    compared = [line for line in shown(result.lines, every) if line.verdict not in ONE_SIDED]
    for row, lines in _by_row(compared).items():
        text.append("\n" + row, style="bold")
        for line in lines:
            style = {REGRESSED: "red", CRASHED: "red", IMPROVED: "green"}.get(line.verdict)
            values = cell(line.old), cell(line.new), line.change, line.threshold, line.verdict
            text.append("\n" + _diff_line((f"  {line.label}", *values)), style=style)
    return text


def _diff_line(values: tuple[str, ...]) -> str:
    """One line of :func:`diff_table`: the first column left, the numbers right, the verdict."""
    first, *numbers, verdict = values
    cells = [first[: DIFF_WIDTHS[0]].ljust(DIFF_WIDTHS[0])]
    cells += [v[:w].rjust(w) for v, w in zip(numbers, DIFF_WIDTHS[1:])]
    return "".join(cells) + "  " + verdict


def _by_row(lines: list[Line]) -> dict[str, list[Line]]:
    """``lines`` grouped by their row, in order."""
    rows: dict[str, list[Line]] = {}
    for line in lines:
        rows.setdefault(line.row, []).append(line)
    return rows


def show_diff(result: Diff, paths: list[Path], every: bool = False) -> None:
    """Print what is compared, the configuration keys that differ, the table, the verdict.

    The table has the changed lines (``every``: all of them); last, where it was written.
    """
    console.print(f"{result.kind} folders: {result.old} (old) -> {result.new} (new)")
    for key, (old, new) in result.config_differences.items():
        console.print(Text(f"configuration differs: {key}: {old!r} -> {new!r}", style="yellow"))
    if any(line.verdict not in ONE_SIDED for line in shown(result.lines, every)):
        out_console.print(diff_table(result, every))
    for verdict in ONE_SIDED:
        rows = [line.row for line in result.lines if line.verdict == verdict]
        if rows:
            console.print(f"{verdict}: {', '.join(rows)}")
    style = "red" if result.exit_status else "green"
    console.print(Text(summary_line(result), style=style))
    console.print(f"written: {', '.join(str(p) for p in paths)}")
