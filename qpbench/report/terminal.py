"""What the terminal shows.

Progress bars, the comparison table (80 columns), the warnings a user must read, and
``qpbench diff``'s table (:func:`diff_table`, 80 columns too).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

from qpbench.report import tables
from qpbench.report.diff import CRASHED, IMPROVED, ONE_SIDED, REGRESSED, Diff, Line
from qpbench.report.diff_files import cell, shown, summary_line
from qpbench.report.fit import Grid, fitted
from qpbench.report.progress import Bar, bar_for
from qpbench.report.progress import comparison_progress as comparison_progress
from qpbench.report.progress import stop as stop
from qpbench.report.notices import folder_alerts


console = Console(stderr=True, soft_wrap=True)  # messages are lines: never wrapped


#: Tables and summaries: as wide as the terminal (of any standard stream, piped or not), else
#: ``COLUMNS``, else 80 columns (rich's rule).
out_console = Console()


def progress_bar() -> Bar:
    """The progress display of every long command: a live bar on a terminal, plain lines
    elsewhere (:mod:`qpbench.report.progress`)."""
    return bar_for(console)


def print_grid(grid: Grid, title: str | None, caption: str | None = None) -> None:
    """``grid`` on stdout under ``title``, split into as many tables as the width needs
    (:func:`fitted`), each next one under ``(continued)``."""
    for number, table in enumerate(fitted(grid, out_console.width, caption)):
        heading = title if number == 0 else "(continued)"
        if heading:
            out_console.print(Text(heading, style="italic"))
        out_console.print(table)


def show_folder(
    out: Path, summaries: list[dict[str, Any]], title: str, left_out: list[str]
) -> None:
    """Print the table of a rendered result folder, its warnings, and what was left out."""
    notes = "\n".join(tables.terminal_notes(summaries)) or None
    print_grid(comparison_grid(summaries), title, notes)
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


def comparison_grid(summaries: list[dict[str, Any]]) -> Grid:
    """The terminal's comparison table (:data:`qpbench.report.tables.TERMINAL_COLUMNS`), rows
    in red where a run crashed, failed or is unsafe."""
    styles = [
        "red" if s.get("error") or s.get("failures") or s.get("safe") is False else None
        for s in summaries
    ]
    headers = [header for header, _ in tables.TERMINAL_COLUMNS]
    return Grid(headers, tables.terminal_rows(summaries), styles=styles)


def comparison_table(summaries: list[dict[str, Any]], title: str) -> Table:
    """The terminal's comparison table in one piece (readable at 80 columns), its notes under it.

    Its columns: :data:`qpbench.report.tables.TERMINAL_COLUMNS`; :func:`show_folder` splits it
    where a terminal is narrower (:func:`print_grid`).
    """
    notes = "\n".join(tables.terminal_notes(summaries)) or None
    table = fitted(comparison_grid(summaries), 10**6, notes)[0]
    table.title = title
    return table


def print_warnings(summaries: list[dict[str, Any]]) -> None:
    """The lines of :func:`qpbench.report.notices.folder_alerts`, each ``warning: ...``: red
    where a run crashed, failed or is unsafe (``BACKEND UNSAFE: ...``), yellow where not."""
    for alert in folder_alerts(summaries):
        console.print(Text(f"warning: {alert.text}", style="red" if alert.alarm else "yellow"))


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
    """One line of :func:`diff_table`: the first column left, the numbers right, the verdict.

    Nothing is cut: a label wider than its column gets a line of its own, a wider value
    pushes the rest right.
    """
    first, *numbers, verdict = values
    head = "" if len(first) > DIFF_WIDTHS[0] else first
    cells = [head.ljust(DIFF_WIDTHS[0])] + [v.rjust(w) for v, w in zip(numbers, DIFF_WIDTHS[1:])]
    line = "".join(cells) + "  " + verdict
    return line if head == first else f"{first}\n{line}"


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
