"""Terminal tables that fit the terminal's width, every cell whole.

A table wider than the console is split into parts that each fit, the key
columns (the backend, the quantity) repeated in every part; headers wrap at
their spaces, cells never (a number or a name is never cut with "…").  The
width is the console's: the terminal's (of stdin, stdout or stderr, piped or
not), else ``COLUMNS``, else 80 (rich's rule, ``docs/cli.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rich.table import Table
from rich.text import Text

#: Spaces between two columns (box None, padding 1 on either side of a cell).
GAP = 2


@dataclass(frozen=True)
class Grid:
    """A table as strings: ``headers`` (wrapped at their line breaks, else spaces), ``rows``.

    ``keys``: how many leading columns every part repeats; ``styles``: a row's style
    (None: plain); ``left``: how many leading columns are left-justified.
    """

    headers: Sequence[str]
    rows: Sequence[Sequence[str]]
    keys: int = 1
    styles: Sequence[str | None] = ()
    left: int = 1


def column_width(header: str, cells: Sequence[str]) -> int:
    """The width of a column: its widest cell, or its header's if wider.

    A header's width is its longest line where it has line breaks (they say where it wraps),
    else its longest word (it wraps at its spaces).
    """
    parts = header.splitlines() if "\n" in header else header.split()
    return max([len(c) for c in cells] + [max((len(p) for p in parts), default=0)])


def widths(grid: Grid) -> list[int]:
    """Each column's :func:`column_width`."""
    return [
        column_width(header, [row[i] for row in grid.rows]) for i, header in enumerate(grid.headers)
    ]


def parts(grid: Grid, width: int) -> list[list[int]]:
    """The columns of each part of ``grid`` at ``width``: the keys, then as many as fit.

    A column too wide for a part of its own still gets one (the only way not to cut it).
    """
    sizes = widths(grid)
    keys = list(range(grid.keys))
    base = sum(sizes[: grid.keys]) + GAP * max(grid.keys - 1, 0)
    groups: list[list[int]] = []
    current: list[int] = []
    used = base
    for index in range(grid.keys, len(sizes)):
        extra = sizes[index] + (GAP if keys or current else 0)
        if current and used + extra > width:
            groups.append(current)
            current, used = [], base
            extra = sizes[index] + (GAP if keys else 0)
        current.append(index)
        used += extra
    if current or not groups:
        groups.append(current)
    return [keys + group for group in groups]


def fitted(grid: Grid, width: int, caption: str | None = None) -> list[Table]:
    """``grid`` as rich tables no wider than ``width`` (:func:`parts`), ``caption`` under the last.

    Untitled: a title is a line of its own, wrapped at the terminal's width, not the table's
    (:func:`qpbench.report.terminal.print_grid`).
    """
    sizes = widths(grid)
    chosen = parts(grid, width)
    tables = []
    for number, columns in enumerate(chosen):
        table = Table(
            caption=caption if number == len(chosen) - 1 else None,
            box=None,
            pad_edge=False,
            header_style="bold",
            caption_justify="left",
        )
        for index in columns:
            table.add_column(
                Text(grid.headers[index]),  # Text: "[mm]" is no markup
                justify="left" if index < grid.left else "right",
                width=sizes[index],
                no_wrap=False,
                overflow="fold",
            )
        for i, row in enumerate(grid.rows):
            style = grid.styles[i] if i < len(grid.styles) else None
            table.add_row(*(Text(row[index]) for index in columns), style=style)
        tables.append(table)
    return tables
