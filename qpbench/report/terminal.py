"""What the terminal shows.

Progress bars, the comparison table (80 columns), the warnings a user must read.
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
